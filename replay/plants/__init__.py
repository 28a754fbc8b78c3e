"""The plants the engine runs against: the log plant (our logs), the bag plant (ROS 1 and
ROS 2 bags of a real robot), the kinematic plant, and the registry through which other
packages add theirs (the PyBullet plant of ``sim_recorder``)."""
