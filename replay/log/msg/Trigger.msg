# A trigger policy's decision at a trigger step, with the terms of condition (19).
std_msgs/Header header     # stamp = simulation time of step k
int64 k                    # step index
int64 d                    # inputs applied open loop before the next trigger [steps]
string policy
bool certified             # (19) holds at d
int64 d_largest            # largest d with (19) [steps]
int64 d_first              # last d before the first failure of (19) [steps]
int64 ties                 # candidates with |margin| <= tie_eps
bool has_terms             # the arrays below are set (index d-1)
int64[] terms_d            # candidate d [steps]
float64[] l_q              # [cost units]
float64[] l_s              # [cost units]
float64[] l_p              # [cost units]
float64[] ce_term          # C_E C_f^{N-d} xi_bar [cost units]
float64[] rhs              # right-hand side of (19) [cost units]
float64[] margin           # sigma L_Q - rhs [cost units]; (19) holds where >= 0
bool[] holds
