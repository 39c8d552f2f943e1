"""
What a call costs cold on this host: why the default plan misses issue 18's 0.5 ms, measured.

Each probe runs after ``--idle`` s (0.1) of sleep, as a replan in a robot graph comes, and again
at once (warm); medians of ``--samples``. Probes, smallest first: a Python call; distinct numpy
calls; compiled kernels on prepared arrays (one, and the two a default plan's solve and first
block take); the node's own steps of a 100-waypoint default replan on the general path, each
alone (read, the plan, the first block) and together (``Replanner.plan`` with the direct path
off); the direct path (ros/direct.py: its kernel call alone, ``direct.plan``, and
``Replanner.plan``, what bench_planning times, and the build of its trajectory that the node
does after the hand-over, timed alone; each with the arrays it fills allocated ahead,
as the node allocates them after a hand-over, ``Replanner.prepare``). One more probe spins for
the idle time instead of sleeping: if it is still cold, idle CPU states are not the cause (or
not all of it), the caches are (other tenants of the host between our calls).

Writes bench/results/cold.json and cold.md. From the repository root::

    .venv/bin/python -m bench.bench_cold [--samples 60] [--idle 0.1]
"""

import argparse
import json
from pathlib import Path
import platform
import statistics
import time
from types import SimpleNamespace

import numpy as np
from rclpy.serialization import serialize_message

from orientation_planner.core import kernels, quaternion as quat
from orientation_planner.core.config import DEFAULTS, make_config
from orientation_planner.core.orientation import DEFAULT_MIN_NORM, NORM_RESOLUTION
from orientation_planner.core.replan import plan_input
from orientation_planner.core.scaling import SpeedSchedule
from orientation_planner.core.waypoints import CHECK_BOUNDS
from orientation_planner.ros import direct, messages, replanner
from orientation_planner.ros.plan import FIRST_BLOCK, Grid, Origin, Plan
from orientation_planner.ros.replanner import Replanner
from orientation_planner.ros.ticker import Basis

RESULTS = Path(__file__).resolve().parent / 'results'
PERIOD_NS = 1_000_000           # 1 kHz
NOW_NS = 500 * PERIOD_NS        # the served plan is moving here
WAYPOINTS = 100


def _numpy_calls(count):
    """Return a probe making ``count`` (1, 5 or 10) distinct numpy calls on small arrays."""
    a, b = np.random.default_rng(1).random((WAYPOINTS, 7)), np.arange(1.0, WAYPOINTS + 1.0)
    calls = [lambda: np.empty(WAYPOINTS), lambda: np.ascontiguousarray(a[:, :3]),
             lambda: np.arange(8), lambda: np.concatenate([b, b]), lambda: a[:, 3:] / b[:, None],
             lambda: np.empty(7), lambda: np.ascontiguousarray(a[:, 3:]), lambda: np.zeros(3),
             lambda: b.any(), lambda: np.minimum(b, 1.0)][:count]

    def probe():
        for call in calls:
            call()
    return probe


def _python_calls(count):
    """Return a probe making ``count`` calls of a small Python function."""
    def step(x):
        return x + 1

    def probe():
        x = 0
        for _ in range(count):
            x = step(x)
    return probe


class DefaultReplan:
    """A 100-waypoint default replan continuing a moving served plan at 1 kHz, and its steps."""

    def __init__(self) -> None:
        """Plan a served plan and four inputs, as bench_planning does."""
        rng = np.random.default_rng(7)

        def message():
            positions = np.cumsum(rng.normal(0.0, 0.3, (WAYPOINTS, 3)), axis=0)
            quats = quat.from_rotvec(np.cumsum(rng.normal(0.0, 0.3, (WAYPOINTS, 3)), axis=0))
            return serialize_message(messages.pose_array_message('', positions, quats))

        self.parameters = SimpleNamespace(config=make_config({**DEFAULTS, 'rate_hz': 1000.0}),
                                          changes=0)
        self.replanner = Replanner(None, {'waypoints': SimpleNamespace(
            read=messages.read_pose_array, kind=messages.InputKind.POSE_ARRAY)},
            self.parameters, time.monotonic_ns)
        self.grid, self.schedule = Grid(0, PERIOD_NS), SpeedSchedule.start(1.0, 0)
        self.served, _ = self.replanner.plan('waypoints', message(), 0,
                                             Basis(None, self.grid, 0, 0, self.schedule))
        self.basis = Basis(self.served, self.grid, NOW_NS + PERIOD_NS, 1, self.schedule)
        self.served.refill(self.grid, self.grid.first_at(NOW_NS + PERIOD_NS), self.schedule)
        self.data = message()
        self.header = kernels.pose_array_header(self.data)
        self.waypoints = messages.read_pose_array(self.data)
        self.replan = self.plan_input()
        self.buffers = None
        self.handed_over = None

    def prepare(self) -> None:
        """Allocate what the next direct plan fills, as the node does after a hand-over."""
        self.replanner.prepare()
        self.buffers = kernels.PlanBuffers.allocate(WAYPOINTS, FIRST_BLOCK)

    def replanner_plan(self) -> None:
        """Run Replanner.plan: read, check, plan, first block with the knot check."""
        self.replanner.plan('waypoints', self.data, NOW_NS, self.basis)

    def plan_to_build(self) -> None:
        """Run Replanner.plan and keep the plan, whose trajectory is not built yet."""
        self.handed_over, _ = self.replanner.plan('waypoints', self.data, NOW_NS, self.basis)

    def build(self) -> float:
        """Build the kept plan's trajectory, as the node does after the hand-over -> duration."""
        return self.handed_over.trajectory.duration

    def general_plan(self) -> None:
        """Run Replanner.plan with the direct path off: the general path's whole replan."""
        replanner.direct = SimpleNamespace(plan=lambda *args: None)
        try:
            self.replanner.plan('waypoints', self.data, NOW_NS, self.basis)
        finally:
            replanner.direct = direct

    def direct_plan(self) -> None:
        """Run direct.plan: the direct path to its Plan, without the Replanner around it."""
        direct.plan(self.parameters.config, 'waypoints', self.data, NOW_NS, self.basis,
                    Origin(NOW_NS, NOW_NS + PERIOD_NS, 1, 0), self.buffers)

    def direct_kernel(self) -> None:
        """Run the direct path's one kernel call (kernels.pose_plan) from the served row."""
        basis = self.basis
        row = basis.served.state_row(basis.grid, basis.next_tick_ns, basis.schedule)
        kernels.pose_plan(self.data, self.header, 1.0, None, row, CHECK_BOUNDS, True,
                          DEFAULT_MIN_NORM, NORM_RESOLUTION, 0, PERIOD_NS, FIRST_BLOCK,
                          self.buffers)

    def read(self) -> None:
        """Read the PoseArray's CDR bytes (messages.read_pose_array)."""
        messages.read_pose_array(self.data)

    def plan_input(self):
        """Run core.replan.plan_input on the read waypoints, from the served plan's state."""
        served, grid, schedule = self.served, self.grid, self.schedule
        return plan_input(self.parameters.config, self.waypoints, NOW_NS, NOW_NS + PERIOD_NS,
                          lambda stamp: served.state(grid, stamp, schedule), check_knots=False)

    def first_block(self) -> None:
        """Sample the first block of ticks with the knot check (Plan.first_block)."""
        replan = self.replan
        plan = Plan(replan.trajectory, replan.start_ns, 'waypoints', WAYPOINTS,
                    replan.start_state)
        plan.first_block(self.grid, self.grid.first_at(replan.start_ns), self.schedule)


def _kernel_probes():
    """Return probes of compiled kernels on prepared arrays: one call, and the solve's two."""
    compiled = kernels.COMPILED
    if compiled is None:
        return {}
    rng = np.random.default_rng(3)
    times, points = 0.5 * np.arange(float(WAYPOINTS)), rng.random((WAYPOINTS, 3))
    quats = quat.normalize(rng.normal(size=(WAYPOINTS, 4)))
    slope = np.zeros(7)
    outputs = (np.empty((WAYPOINTS, 4)), np.empty((4, 7, WAYPOINTS - 1)),
               np.empty(WAYPOINTS - 1), np.empty(WAYPOINTS - 1), np.empty(WAYPOINTS - 1))
    rows = np.empty((WAYPOINTS + 8, kernels.POSE_ROW))

    def solve_and_first_block():
        compiled.pose_spline(times, points, quats, True, slope, slope, 0.25, 1e-3, *outputs)
        compiled.pose_block(times, outputs[1], True, 0, PERIOD_NS, rows)
    return {'1 kernel call (first_duplicate)': lambda: compiled.first_duplicate(points, quats,
                                                                                None),
            '2 kernel calls (spline solve; knots and 8 ticks sampled and checked)':
                solve_and_first_block}


def _time(probe, idle, samples, spin=False, after=lambda: None, before=None):
    """
    Time ``probe`` cold (after ``idle`` s asleep, or spinning) and warm -> medians, us.

    ``after``: called after each timing, untimed (what the node does after a hand-over);
    ``before``: called before each timing, untimed, after the idle time (what comes before the
    step timed).
    """
    cold, warm = [], []
    for _ in range(samples):
        if spin:
            end = time.perf_counter() + idle
            while time.perf_counter() < end:
                pass
        else:
            time.sleep(idle)
        if before is not None:
            before()
        began = time.perf_counter_ns()
        probe()
        cold.append(time.perf_counter_ns() - began)
        after()
        if before is not None:
            before()
        began = time.perf_counter_ns()
        probe()
        warm.append(time.perf_counter_ns() - began)
        after()
    return {'cold_us': statistics.median(cold) / 1e3, 'warm_us': statistics.median(warm) / 1e3,
            'cold_p99_us': sorted(cold)[min(len(cold) - 1, int(0.99 * len(cold)))] / 1e3}


def run(args):
    """Time every probe -> results dict."""
    replan = DefaultReplan()
    probes = {'an empty Python call': _python_calls(0), '10 Python calls': _python_calls(10),
              '1 numpy call': _numpy_calls(1), '5 distinct numpy calls': _numpy_calls(5),
              '10 distinct numpy calls': _numpy_calls(10), **_kernel_probes(),
              'general path: read only': replan.read,
              'general path: plan_input only': replan.plan_input,
              'general path: first block only': replan.first_block,
              'general path: Replanner.plan, the direct path off': replan.general_plan,
              'direct path: its kernel call (kernels.pose_plan)': replan.direct_kernel,
              'direct path: direct.plan': replan.direct_plan,
              'direct path: Replanner.plan (all of it, to the hand-over)': replan.replanner_plan,
              'direct path: its trajectory built after the hand-over (Replanner.plan before '
              'it, untimed)': replan.build}
    direct_probes = [name for name in probes if name.startswith('direct path')]
    results = {name: _time(probe, args.idle, args.samples,
                           after=replan.prepare if name in direct_probes else lambda: None,
                           before=replan.plan_to_build if probe == replan.build else None)
               for name, probe in probes.items()}
    results['Replanner.plan after spinning, not sleeping'] = _time(
        replan.replanner_plan, args.idle, args.samples, spin=True, after=replan.prepare)
    return {'machine': {'python': platform.python_version(), 'idle_s': args.idle,
                        'samples': args.samples, 'compiled_kernels': kernels.COMPILED is not None},
            'probes': results}


def markdown(results):
    """Render results as bench/results/cold.md."""
    machine = results['machine']
    lines = ['# What a call costs cold (bench/bench_cold.py)', '',
             f'Each probe after {machine["idle_s"]:g} s asleep (cold), then again at once (warm); '
             f'medians of {machine["samples"]}, Python {machine["python"]}, compiled kernels: '
             f'{"yes" if machine["compiled_kernels"] else "no"}.', '',
             '| probe | cold us | cold p99 us | warm us | cold / warm |',
             '| --- | ---: | ---: | ---: | ---: |']
    for name, row in results['probes'].items():
        ratio = row['cold_us'] / row['warm_us'] if row['warm_us'] > 0 else float('nan')
        lines.append(f'| {name} | {row["cold_us"]:.1f} | {row["cold_p99_us"]:.1f} | '
                     f'{row["warm_us"]:.1f} | {ratio:.1f}x |')
    probes = results['probes']
    general = probes['general path: Replanner.plan, the direct path off']
    plan = probes['direct path: Replanner.plan (all of it, to the hand-over)']
    built = probes['direct path: its trajectory built after the hand-over (Replanner.plan '
                   'before it, untimed)']
    spun = probes['Replanner.plan after spinning, not sleeping']
    steps = sum(probes[f'general path: {name} only']['cold_us']
                for name in ('read', 'plan_input', 'first block'))
    lines += ['', 'Reading: cold, a numpy call costs tens of microseconds and a Python call a '
              'few, where warm they cost a microsecond or two; the general path\'s replan of a '
              f'few hundred of them is cold {general["cold_us"] / general["warm_us"]:.1f} '
              f'times its warm time. Its steps alone add up to {steps:.0f} us, more than the '
              f'whole ({general["cold_us"]:.0f} us): they share what the first one brings back '
              'into the caches. The direct path makes the same replan in one kernel call and '
              f'the Python around it: {plan["cold_us"]:.0f} us cold, '
              f'{general["cold_us"] / plan["cold_us"]:.1f} times faster, to the hand-over; '
              'its trajectory\'s objects are built after it, '
              f'{built["cold_us"]:.0f} us more, timed alone (on caches the plan has just '
              'warmed). After spinning '
              f'instead of sleeping it takes {spun["cold_us"]:.0f} us, '
              f'{spun["cold_us"] / spun["warm_us"]:.1f} times warm: idle CPU states are not '
              'the cause, or not all of it; what else runs on the host between two replans '
              'is. The two kernel calls are the compiled floor of the general path\'s solve '
              'and first block; a kernel call costs tens of microseconds cold whatever it '
              'does, and a few more for each array it takes.', '']
    return '\n'.join(lines)


def main():
    """Run the probes and write bench/results/cold.json and cold.md."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('--samples', type=int, default=60, help='timings per probe')
    parser.add_argument('--idle', type=float, default=0.1, help='sleep before each, s')
    parser.add_argument('--output', default=str(RESULTS / 'cold'),
                        help='results path without extension')
    args = parser.parse_args()
    results = run(args)
    output = Path(args.output)
    output.with_suffix('.json').write_text(json.dumps(results, indent=2) + '\n')
    output.with_suffix('.md').write_text(markdown(results))
    print(markdown(results))


if __name__ == '__main__':
    main()
