# The paper's second simulation (section 4): orientation through five intermediate Euler
# parameters at T = [0, 0.5, 1, 1.5, 2] s while the body moves on the helix
# r(t) = [0.5 cos(w t), 0.5 sin(w t), 0.2 t] m. The paper does not give w: we use pi rad/s, one
# full turn in the 2 s of the motion. Quaternions are the paper's, printed to 4 digits (their
# norms are 1 within 6e-5; the loader normalises them and says so).
frame_id: world
orientation: {method: spline, timing_law: cubic, shortest_path: true}
position:
  path: helix
  helix: {center: [0.0, 0.0, 0.0], radius: 0.5, angular_rate: 3.141592653589793, climb_rate: 0.2}
limits: {max_angular_velocity: 0.0, max_angular_acceleration: 0.0}   # 0: no limit
waypoints:
  - {t: 0.0, position: [0.5, 0.0, 0.0], orientation: {wxyz: [0.7071, 0.0, 0.6124, -0.3536]}}
  - {t: 0.5, orientation: {wxyz: [0.8457, -0.0363, 0.3141, -0.4300]}}
  - {t: 1.0, orientation: {wxyz: [0.9808, 0.0, 0.1951, 0.0]}}
  - {t: 1.5, orientation: {wxyz: [0.8140, 0.2614, -0.0700, 0.5139]}}
  - {t: 2.0, orientation: {wxyz: [0.4305, 0.5610, 0.0923, 0.7011]}}
