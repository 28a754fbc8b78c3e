# Wall-clock and CPU costs of one trigger step (the only wall-clock data in the log).
std_msgs/Header header     # stamp = simulation time of step k
int64 k                    # step index
float64 vta_ms             # VTA wall time [ms] (image encode/decode excluded)
float64 vta_cpu_ms         # VTA process CPU time [ms]
float64 mpc_ms             # OCP solve wall time [ms]
float64 mpc_cpu_ms         # OCP solve process CPU time [ms]
float64 encode_ms          # PNG encode of this frame by the log writer [ms]
float64 decode_ms          # image decode of this frame by the plant [ms]
