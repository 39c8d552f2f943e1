# Parameters of planner_node (node name orientation_planner); every one it declares.
#   ros2 run orientation_planner planner_node --ros-args --params-file config/planner.yaml
# Read-only parameters (frame_id, twist_frame, body_frame_id, initial_pose, tick_priority,
# record*, autostart) are fixed at start-up; the others can change at run time (ros2 param set)
# and take effect at the next tick or plan (or, before the lifecycle configure transition, are
# checked by it). Numbers may be typed as integers (rate_hz: 50, [0, 0, 1]).
# The key /** matches the node under any namespace and name (ros2 launch ... namespace:=/l1);
# a key orientation_planner: would match only the node at the root namespace.
/**:
  ros__parameters:
    rate_hz: 100.0                  # output rate of pose, twist and accel, Hz (1 to 2000)
    frame_id: world                 # fixed frame of inputs and outputs; others are rejected
    twist_frame: fixed              # axes of twist and accel: fixed (frame_id) | body: R(q)^T
                                    #   v, omega, a, alpha (fixed-frame vectors in body axes)
    body_frame_id: tool0            # header.frame_id of twist and accel with twist_frame body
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
    start_tolerance:                # continuous: a waypoint 0 replaced by the commanded state
      position: 0.01                #   further than this from it, m, or rad, is warned about
      orientation: 0.01             #   (log, diagnostics WARN); the plan is taken all the same
    speed_scaling: 1.0              # speed factor in [0, 1] at start (the plan's clock rate);
                                    #   a run-time set is a new target, as on the topic
    speed_scaling_ramp: 0.5         # s for a full 0 to 1 change of the factor (> 0)
    limits:                         # 0: no limit (else >= 1e-150); met as retime says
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
    tick_priority: 50               # SCHED_FIFO priority 1-99 of the tick thread, as
                                    #   ros2_control's thread_priority (needs CAP_SYS_NICE or an
                                    #   rtprio limit; refused: one warning, normal scheduling);
                                    #   0: normal scheduling
    record: true                    # record inputs and outputs to a rosbag2 MCAP bag
    record_dir: ~/.ros/orientation_planner   # parent directory of the bags
    record_max_bytes: 0             # next file of the bag after this many bytes; 0: no limit
    record_max_duration: 0.0        # next file of the bag after this many s; 0: no limit
    autostart: true                 # configure and activate at start-up; false: wait in
                                    #   unconfigured for a lifecycle manager's change_state
