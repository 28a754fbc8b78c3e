# The plant's realised twists of a trigger's plan (trigger.actuation = "plant", beside its Plan).
std_msgs/Header header     # stamp = simulation time of step k
int64 k                    # step index of the trigger
uint32 horizon             # m: the plan's first m inputs (N - 1 for certified and event, else 1)
float64[] realised         # (m*6) twists the plant's kinematic model realises for them [m/s, rad/s]
