"""The ROS 2 side: parameters, messages, the tick loop, the planner node, send and replay."""
