"""
What ``twist_frame: body`` costs the tick thread and the recorder: StateCdr, fixed against body.

``.venv/bin/python -m bench.bench_twist_frame`` times, interleaved, one tick's ``StateCdr.pack``
(what the tick thread does per tick) and a recorded run's ``pack_columns`` (256 ticks, what the
writer thread does) with fixed-frame and body-axes twists, and writes
``bench/results/twist_frame.md``.
"""

from pathlib import Path
import platform
import time

import numpy as np

from bench.timer import paired
from orientation_planner.core import quaternion as quat
from orientation_planner.core.trajectory import TrajectorySample
from orientation_planner.ros import messages

RUN = 256                   # ticks of a recorded run (ros/plan.py BLOCK)
REPEATS = 15
RESULTS = Path(__file__).resolve().parent / 'results' / 'twist_frame.md'


def _rows(count: int) -> messages.SampleRows:
    rng = np.random.default_rng(1)
    p, v, a, omega, alpha = (rng.normal(size=(count, 3)) for _ in range(5))
    return messages.sample_rows(TrajectorySample(
        np.arange(count) * 0.01, p, v, a, quat.normalize(rng.normal(size=(count, 4))), omega,
        alpha))


def main() -> None:
    """Time both sides, print and write the table."""
    rows = _rows(RUN)
    stamps = 10 ** 18 + np.arange(RUN, dtype=np.int64) * 10 ** 6
    fixed, body = messages.StateCdr('world'), messages.StateCdr('world', 'tool0')
    one = rows[7]
    tick = paired(lambda: body.pack(10 ** 18, one), lambda: fixed.pack(10 ** 18, one), REPEATS)
    run = paired(lambda: body.pack_columns(stamps, rows.array),
                 lambda: fixed.pack_columns(stamps, rows.array), REPEATS)
    lines = [
        '# twist_frame body: the cost of packing twist and accel in body axes',
        '',
        f'`bench/bench_twist_frame.py`, {time.strftime("%Y-%m-%d %H:%M:%S %z")}, '
        f'{platform.processor() or platform.machine()}, Python {platform.python_version()}; '
        f'medians of {REPEATS} interleaved runs on this shared 2-core machine (other work ran '
        'beside it).',
        '',
        '| what | fixed | body | body / fixed |',
        '| --- | --- | --- | --- |',
        f'| one tick, `StateCdr.pack` (tick thread) | {tick["theirs_s"] * 1e6:.2f} us | '
        f'{tick["ours_s"] * 1e6:.2f} us | {1 / tick["ratio"]:.2f} |',
        f'| a run of {RUN} ticks, `pack_columns` (writer thread) | {run["theirs_s"] * 1e6:.1f} us '
        f'| {run["ours_s"] * 1e6:.1f} us | {1 / run["ratio"]:.2f} |',
        '',
        'Body axes rotate the four vectors of a tick by R(q)^T in plain float arithmetic in the '
        'tick thread (the same operations as the vectorised run, so both give the same bytes); '
        'at 1 kHz the extra time per second is the difference of the first row times 1000.',
    ]
    RESULTS.write_text('\n'.join(lines) + '\n', encoding='utf-8')
    print('\n'.join(lines))


if __name__ == '__main__':
    main()
