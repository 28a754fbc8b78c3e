# The plant's realised twists of a trigger's plan (trigger.actuation = "plant", beside its Plan).
std_msgs/Header header     # stamp = simulation time of step k
int64 k                    # step index of the trigger
uint32 horizon             # N
float64[] realised         # (N*6) twists the plant's kinematic model realises for the plan's inputs [m/s, rad/s]
