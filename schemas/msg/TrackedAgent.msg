# stylepredict_msgs/msg/TrackedAgent — one agent's state at one instant, in a fixed frame.
string id            # stable within the episode (source ids kept as strings)
float64 x            # [m] position in the episode's fixed frame (header.frame_id)
float64 y            # [m]
float64 vx           # [m/s] velocity; NaN when the source does not know it
float64 vy           # [m/s]
float64 heading      # [rad] yaw, counter-clockwise from +x; NaN when unknown
int16 lane           # lane index where known, -1 when unknown
string agent_type    # car, truck, bus, motorcycle, pedestrian, unknown
string label         # driver class where a simulator knows it (aggressive|conservative), else ""
