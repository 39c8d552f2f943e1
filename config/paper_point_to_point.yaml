# The paper's first simulation (section 4): point to point from {r0, R0} to {r1, R1} in
# T = 2 s with the cubic law s(t) = 3 t^2 / T^2 - 2 t^3 / T^3, along a straight line.
# R0 and R1 are the paper's matrices (4 digits); eq. 9 gives xi0 = [0.5324 0.0076 0.8098 -0.2464]
# and xi1 = [0.3721 -0.3808 -0.7363 -0.4176]. Their dot product is -0.298: with shortest_path
# true the planner turns the short way (flipping xi1); set it to false for the paper's own
# signs, which turn the long way round.
frame_id: world
orientation: {method: point_to_point, timing_law: cubic, shortest_path: true}
position: {path: line}
waypoints:
  - t: 0.0
    position: [0.50, 0.00, 0.00]
    orientation:
      matrix: [[-0.4330, 0.2746, 0.8585], [-0.2500, 0.8785, -0.4071], [-0.8660, -0.3909, -0.3117]]
  - t: 2.0
    position: [0.00, 0.50, 0.50]
    orientation:
      matrix: [[-0.4330, 0.8716, -0.2298], [0.2500, 0.3611, 0.8984], [0.8660, 0.3316, -0.3743]]
