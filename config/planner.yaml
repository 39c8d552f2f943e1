# Parameters of planner_node (node name orientation_planner); every one it declares.
#   ros2 run orientation_planner planner_node --ros-args --params-file config/planner.yaml
# Read-only parameters (frame_id, initial_pose, tick_priority, record*) are fixed at start-up;
# the others can change at run time (ros2 param set) and take effect at the next tick or plan.
orientation_planner:
  ros__parameters:
    rate_hz: 100.0                  # output rate of pose, twist and accel, Hz (1 to 2000)
    frame_id: world                 # fixed frame of inputs and outputs; others are rejected
    segment_duration: 1.0           # PoseArray: s between waypoints unless waypoint_times fits
    waypoint_times: []              # PoseArray: knot times, s from the start (0 first), used
                                    #   when their count equals the poses; [] (unset): unused
    orientation_method: spline      # spline | point_to_point | slerp
    timing_law: cubic               # cubic | quintic | septic | harmonic | cycloidal
    position_path: spline           # spline | line | arc | helix | hold
    helix:
      center: [0.0, 0.0, 0.0]       # helix axis point x y z, m
      radius: 0.5                   # m
      angular_rate: 3.141592653589793   # rad/s (the paper's helix: one turn in 2 s)
      climb_rate: 0.2               # m/s along z
      phase: 0.0                    # helix angle at the start, rad
    arc:                            # position_path arc: exactly one of center and via
      center: []                    # arc center x y z, m; [] (unset): none
      via: []                       # a point x y z the arc passes through, m; []: none
    shortest_path: true             # flip quaternion signs so each segment turns the short way
    replan: continuous              # continuous: from the commanded state | restart
    limits:                         # 0: no limit; met as retime says
      max_angular_velocity: 0.0     # rad/s
      max_angular_acceleration: 0.0  # rad/s^2
      max_linear_velocity: 0.0      # m/s
      max_linear_acceleration: 0.0  # m/s^2
      retime: uniform               # uniform: slow the whole plan down by one factor | optimal:
                                    #   the fastest timing along the same path within the
                                    #   limits, never faster than the plan itself
    hold_after_end: true            # after the end keep publishing the final pose at rest
    initial_pose: []                # x y z qx qy qz qw held before the first plan; []: none
    max_waypoints: 1000             # inputs with more waypoints are refused unread (their
                                    #   pose count read from the CDR bytes; not recorded)
    max_knot_time: 3600.0           # s: inputs whose last knot is later are rejected
    max_start_delay: 60.0           # s: inputs stamped to start later than this are rejected
    tick_priority: 50               # SCHED_FIFO priority 1-99 of the tick thread, as ros2_control's
                                    #   thread_priority (needs CAP_SYS_NICE or an rtprio limit;
                                    #   refused: one warning, normal scheduling); 0: normal scheduling
    record: true                    # record inputs and outputs to a rosbag2 MCAP bag
    record_dir: ~/.ros/orientation_planner   # parent directory of the bags
    record_max_bytes: 0             # next file of the bag after this many bytes; 0: no limit
    record_max_duration: 0.0        # next file of the bag after this many s; 0: no limit
