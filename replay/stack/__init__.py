"""The controller stack: the IBVS model (1)-(5), the constants of Section IV, the weights,
the trackers (VTA), the OCP (9a)-(9d) and its back-ends, and the trigger policies (19)."""
