# stylepredict_msgs/msg/AgentBehavior — one agent's centrality, styles and predicted behaviour at one instant.
string id                     # agent id, as in TrackedAgent.id
float64 x                     # [m] position in header.frame_id (the tracks' fixed frame)
float64 y                     # [m]
float64 closeness             # ζ_c[t], closeness centrality on the frame's traffic graph
float64 degree                # ζ_d[t], accumulated degree centrality (new slower neighbours)
float64 closeness_fit         # ζ_c(t), the regularised sliding-window polynomial
float64 degree_fit            # ζ_d(t)
float64 sle_overspeeding      # abs ζ_d′(t)
float64 sie_overspeeding      # abs ζ_d″(t)
float64 sle_overtaking        # abs ζ_c′(t)
float64 sie_overtaking        # abs ζ_c″(t)
float64 sle_sudden_lane_change  # abs ζ_c′(t)
float64 sie_sudden_lane_change  # abs ζ_c″(t)
float64 sle_weaving           # sharp critical points of ζ_c within the weaving window
float64 sie_weaving           # ε-sharpness at a kept critical point, else 0
string behavior               # predicted class: aggressive | conservative
float64 p_aggressive          # predicted probability of "aggressive" [0, 1]
float64 p_conservative        # 1 - p_aggressive
string dominant_style         # style whose normalised SLE is highest so far (OS|OT|SLC|W), "" if none
