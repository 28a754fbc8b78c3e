# VTA output and what the MPC used, at a trigger step.
std_msgs/Header header     # stamp = simulation time of step k
int64 k                    # step index
bool has_track             # a VTA call ran (features/valid/status/ms/cpu_ms are set)
float64[] features         # (2n) tracked features [px], paper frame; NaN where invalid
bool[] valid               # (n) per point
string status              # "ok", "partial", "lost" or "bad_image"
float64 ms                 # wall time of the VTA call [ms]
float64 cpu_ms             # process CPU time of the VTA call [ms]
bool has_measured
float64[] measured         # (2n) features the MPC used [px] (tracked, gaps predicted)
bool has_depths
float64[] depths           # (n) depths the model used [m]
