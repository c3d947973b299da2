# stylepredict_msgs/msg/BehaviorArray — every agent's behaviour at one frame (stylepredict annotate).
std_msgs/Header header        # stamp: the frame's time; frame_id: the tracks' fixed frame
string episode_id
string predictor              # "rule:running-sle-v1" or "model:<name>" (see docs/REPORT.md)
AgentBehavior[] agents
