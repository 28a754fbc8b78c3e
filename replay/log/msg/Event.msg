# One event of step k ("kind" or "kind: detail").
std_msgs/Header header     # stamp = simulation time of step k
int64 k                    # step index
string kind
bool has_detail            # the event text had ": detail"
string detail
