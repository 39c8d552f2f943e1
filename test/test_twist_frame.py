"""twist_frame body over real DDS: twist and accel in the tool's axes, recorded and verified."""

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import AccelStamped, PoseStamped, TwistStamped
import numpy as np
from orientation_planner.bag.reader import LogFiles, read_log
from orientation_planner.bag.records import PARAMETERS_METADATA
from orientation_planner.core import quaternion as quat
from orientation_planner.core.waypoints import (build_trajectory, PlanOptions, validate_request,
                                                WaypointRequest)
from orientation_planner.ros import messages
from orientation_planner.ros.log_messages import decode, logged_sample
from orientation_planner.verification import verify
import pytest
from ros_fixtures import diagnostics_of, header_stamps, wait_until
from scipy.spatial.transform import Rotation

pytestmark = pytest.mark.ros

NS = messages.NS
SEGMENT = 0.3
POSITIONS = np.array([[0.0, 0.0, 0.0], [0.3, 0.1, 0.0], [0.5, 0.4, 0.2]])
ORIENTATIONS = quat.from_rotvec([[0.0, 0.0, 0.0], [0.3, -0.2, 0.5], [0.1, 0.6, 1.0]])


def _vectors(log, field):
    """(linear, angular) arrays (n, 3) of a TwistStamped or AccelStamped log."""
    values = [getattr(msg, field) for _, msg in log]
    return tuple(np.array([[v.x, v.y, v.z] for v in (getattr(value, part) for value in values)])
                 for part in ('linear', 'angular'))


def test_body_twist_and_accel_are_r_transpose_of_the_fixed_ones(ros, tmp_path):
    planner = ros.planner('/body', rate_hz=200.0, segment_duration=SEGMENT, twist_frame='body',
                          body_frame_id='tcp', record=True, record_dir=str(tmp_path))
    probe = ros.probe('/body')
    poses, twists, accels = (probe.listen(kind, topic) for kind, topic in (
        (PoseStamped, 'pose'), (TwistStamped, 'twist'), (AccelStamped, 'accel')))
    diagnostics = probe.listen(DiagnosticArray, '/diagnostics')
    probe.publish('waypoints', messages.pose_array_message('', POSITIONS, ORIENTATIONS, 0))
    assert wait_until(lambda: (diagnostics_of(diagnostics, planner) or {}).get('state')
                      == 'holding' and len(twists) >= 3 * SEGMENT * 200, timeout=10.0)
    start = messages.seconds_ns(diagnostics_of(diagnostics, planner)['plan_start'])
    ros.remove(planner)

    # The reference: the same waypoints planned here, its fixed-frame vectors turned into the
    # body axes by scipy (the inverse of the rotation of the sampled orientation).
    reference = build_trajectory(validate_request(WaypointRequest(
        SEGMENT * np.arange(3), ORIENTATIONS, POSITIONS, options=PlanOptions())))
    # What the probe had when the node was gone (its thread may still take the last ones in).
    poses, twists, accels = list(poses), list(twists), list(accels)
    common = set(header_stamps(poses)) & set(header_stamps(twists)) & set(header_stamps(accels))
    assert len(common) > 10                 # pose, twist and accel of many ticks compared
    poses, twists, accels = ([item for item, stamp in zip(received, header_stamps(received))
                              if stamp in common] for received in (poses, twists, accels))
    stamps = np.array(header_stamps(twists))
    assert np.array_equal(stamps, header_stamps(accels))
    expected = reference.sample((stamps - start) / NS)
    inverse = Rotation.from_quat(expected.q[:, [1, 2, 3, 0]]).inv()
    by_stamp = dict(zip(header_stamps(poses), (msg.pose.orientation for _, msg in poses)))
    received_q = np.array([[o.w, o.x, o.y, o.z] for o in (by_stamp[s] for s in stamps)])
    assert np.all(np.abs(quat.multiply(quat.conjugate(received_q), expected.q)[:, 1:]) < 1e-9)
    v, omega = _vectors(twists, 'twist')
    a, alpha = _vectors(accels, 'accel')
    for received, fixed in ((v, expected.v), (omega, expected.omega), (a, expected.a),
                            (alpha, expected.alpha)):
        body = inverse.apply(fixed)
        assert np.abs(body - fixed).max() > 0.1      # the axes differ: a test that can fail
        np.testing.assert_allclose(received, body, rtol=0, atol=1e-9)
    assert {msg.header.frame_id for _, msg in twists + accels} == {'tcp'}
    assert {msg.header.frame_id for _, msg in poses} == {'world'}

    # The log holds what went out, and verify plans it again in the same axes.
    bag, = tmp_path.iterdir()
    log = read_log(bag)
    logged = {messages.to_ns(msg.header.stamp): msg
              for msg in map(decode, log.on('twist'))}
    for stamp, (_, msg) in zip(stamps, twists):
        assert logged[stamp] == msg
    # plot LOG reads it back in the fixed frame.
    replayed = logged_sample(log)
    first = min(m.publish_time for m in log.on('pose'))
    again = reference.sample((np.round(replayed.t * NS).astype(np.int64) + first - start) / NS)
    assert len(replayed) >= len(stamps)
    for name in ('v', 'omega', 'a', 'alpha'):
        np.testing.assert_allclose(getattr(replayed, name), getattr(again, name), rtol=0,
                                   atol=1e-9, err_msg=name)
    report = verify(LogFiles(bag))
    assert report.position_error < 1e-9 and report.orientation_error < 1e-9, report.lines
    assert report.velocity_error < 1e-9 and report.omega_error < 1e-9, report.lines
    assert any(line.startswith('max twist deviation') and 'body axes' in line
               for line in report.lines), report.lines
    # The same log claimed with fixed-frame twists no longer matches.
    tampered = LogFiles(bag)
    tampered.metadata[PARAMETERS_METADATA]['twist_frame'] = '"fixed"'
    report = verify(tampered)
    assert report.omega_error > 0.1 and report.worst > 0.1, report.lines
