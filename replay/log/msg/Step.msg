# One control step k of a stibvs run: published every step, LAST of the step's messages.
std_msgs/Header header     # stamp = simulation time of step k
int64 k                    # step index
int64 t_ns                 # simulation time [ns]
bool triggered             # VTA + OCP + trigger decision ran at this step
bool frame_used            # the controller looked at this frame (= triggered)
bool has_truth             # the fields below hold ground truth
float64[] true_features    # (2n) true projection [px], paper frame (origin at image centre)
float64[] true_depths      # (n) true depths [m]
float64[] t_wc             # (16) camera pose in the world, row-major 4x4 [m]
float64[] t_wt             # (16) target pose in the world, row-major 4x4 [m]
bool has_applied           # the plant reported what it did (achieved / joints / power)
bool has_achieved          # /truth/achieved_twist was published
bool has_power             # power_w is modelled
float64 power_w            # locomotion power over the step [W]; 0 when not modelled
float64 decode_ms          # wall time spent decoding this frame [ms]
