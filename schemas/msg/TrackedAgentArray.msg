# stylepredict_msgs/msg/TrackedAgentArray — every agent of one episode at one instant.
std_msgs/Header header   # stamp = the instant; frame_id = the fixed frame of the positions
string episode_id        # the episode this log belongs to ("" = the file's stem)
TrackedAgent[] agents
