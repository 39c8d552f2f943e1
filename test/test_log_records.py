"""The node's metadata records: each is read back as it was written."""

from orientation_planner.bag.records import (numbered, ParameterChange, PARAMETER_CHANGE_METADATA,
                                             parameters_record, read_parameters, Switch,
                                             SWITCH_METADATA)


def test_a_switch_record_reads_back_as_written():
    for switch in (Switch(3, '/ns/waypoints', 10, 20, 30, 40, None),
                   Switch(4, '/ns/waypoint_path', 11, 21, 31, 41, 3, parameter_changes=2)):
        name, data = switch.record()
        assert name == f'{SWITCH_METADATA}/{switch.number}'
        assert all(isinstance(v, str) for v in data.values())     # MCAP metadata: strings
        assert Switch.read(name, data) == switch


def test_a_parameter_change_reads_back_as_written():
    change = ParameterChange(2, 1_797_000_000_123_456_789,
                             {'segment_duration': 0.25, 'waypoint_times': [0.0, 1.5],
                              'position_path': 'helix', 'max_waypoints': 20})
    name, data = change.record()
    assert numbered(name, PARAMETER_CHANGE_METADATA) == 2
    assert ParameterChange.read(name, data) == change
    assert change.describe() == ('segment_duration=0.25, waypoint_times=[0.0, 1.5], '
                                 'position_path="helix", max_waypoints=20')


def test_parameters_round_trip_and_numbers_of_other_records():
    values = {'rate_hz': 100.0, 'arc.center': [], 'initial_pose': None, 'record': True}
    assert read_parameters(parameters_record(values)) == values
    assert numbered(f'{SWITCH_METADATA}/12', SWITCH_METADATA) == 12
    assert numbered(f'{SWITCH_METADATA}/12', PARAMETER_CHANGE_METADATA) is None
    assert numbered('orientation_planner/parameters', SWITCH_METADATA) is None
