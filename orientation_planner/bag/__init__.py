"""rosbag2 and MCAP without rclpy: the MCAP writer, the rosbag2 format, recorder and readers."""
