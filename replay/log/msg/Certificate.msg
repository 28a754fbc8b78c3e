# The certificate of a `certified` trigger (replay/stack/certify.py), beside its Trigger message.
std_msgs/Header header     # stamp = simulation time of step k
int64 k                    # step index of the trigger
int64 d                    # steps until the next trigger [steps]
string phase               # "approach" (plan inputs) or "hold" (V = 0 from the trigger on)
string bound               # what limited d: horizon, image, decrease, eps_hold, d_max, none
float64 error_px           # ||s(k) - s*|| as measured at the trigger [px]
float64 eps_trk            # tracker error bound = beta_0 [px]
float64 eps_hold           # hold tolerance [px]
string model               # digest of the xi model (metadata xi_model_digest)
float64[] beta             # tube radius beta_j, j = 0..d [px] (Lemma 2, tight)
float64[] cf               # C_f(j) along the plan, j = 0..d-1
float64[] xi               # xi_bar(V_j), j = 0..d-1 [px]
float64[] margin           # tight decrease margin for d = 1..N-1 [cost units] (approach)
float64[] image_slack      # tube to the bounds (7), j = 0..d [px]; negative: outside
