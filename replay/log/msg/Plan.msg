# One OCP solve at a trigger step.
std_msgs/Header header     # stamp = simulation time of step k
int64 k                    # step index
uint32 horizon             # N
uint32 input_dim           # inputs per stage (6)
uint32 state_dim           # states per stage (2n = 8)
float64[] inputs           # (N*input_dim) V*(k+j|k), row-major [m/s, rad/s]
float64[] states           # ((N+1)*state_dim) s_hat(k+j|k), row-major [px]
float64 cost               # J* as solved [cost units]
float64 cost_nominal       # J of (9a) without penalty [cost units]
bool success
string status              # the solver's status text or the fallback taken
int64 iterations
float64 solve_ms           # wall time of the solve [ms]
float64 cpu_ms             # process CPU time of the solve [ms]
bool terminal_active
bool terminal_met
float64 terminal_value     # e_N' P e_N [cost units]
string fallback            # "", "shifted" or "zero"
string backend
