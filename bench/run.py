"""
Run the benchmarks and write bench/results: latest.json, latest.md and the PNG plots.

Usage, from the repository root::

    .venv/bin/python -m bench.run [--quick] [--only speed,smoothness,real_motion] [--no-write]

``--quick`` (under two minutes on two cores) stops the build sizes at 10^4 and repeats 3 times;
the full run goes to 10^5 and repeats 9 times.
"""

import argparse
import os
from pathlib import Path
import platform
import sys
import time

if __package__ in (None, ''):              # run as a file: bench/run.py
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    __package__ = 'bench'                  # noqa: A001

from bench import datasets, peers, real_motion, report, smoothness, speed  # noqa: E402

RESULTS = Path(__file__).resolve().parent / 'results'
FAMILIES = ('speed', 'smoothness', 'real_motion')


def machine():
    """CPU, cores, OS, Python, BLAS, and the OPENBLAS_* variables (recorded, never changed)."""
    info = {'python': platform.python_version(), 'platform': platform.platform(),
            'cores': os.cpu_count(), 'cpu': platform.processor() or None,
            'openblas_env': {k: os.environ.get(k) for k in ('OPENBLAS_CORETYPE',
                                                            'OPENBLAS_L2_SIZE',
                                                            'OPENBLAS_NUM_THREADS',
                                                            'OMP_NUM_THREADS')}}
    try:
        with open('/proc/cpuinfo', encoding='utf-8') as stream:
            for line in stream:
                if line.startswith('model name'):
                    info['cpu'] = line.split(':', 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        import threadpoolctl
        info['blas'] = [{k: p.get(k) for k in ('internal_api', 'version', 'architecture',
                                               'num_threads', 'prefix')}
                        for p in threadpoolctl.threadpool_info()]
    except ImportError:
        info['blas'] = 'threadpoolctl not installed'
    return info


def _load():
    """1, 5 and 15 minute load averages: other work on the machine skews absolute times."""
    try:
        return list(os.getloadavg())
    except OSError:
        return None


def versions(packages):
    """Versions of numpy, scipy, the package itself and every peer."""
    import numpy
    import scipy
    out = {'numpy': numpy.__version__, 'scipy': scipy.__version__}
    try:
        import subprocess
        root = Path(__file__).resolve().parents[1]
        out['orientation_planner_commit'] = subprocess.run(
            ['git', 'rev-parse', '--short', 'HEAD'], capture_output=True, text=True,
            cwd=root, check=False).stdout.strip() or None
        # Uncommitted changes to the core: the figures are then not those of the commit.
        out['orientation_planner_modified'] = bool(subprocess.run(
            ['git', 'status', '--porcelain', '--', 'orientation_planner'], capture_output=True,
            text=True, cwd=root, check=False).stdout.strip())
    except OSError:
        out['orientation_planner_commit'] = None
    for name, status in packages.items():
        out[name] = status['version']
    return out


def main(argv=None):
    """Parse the arguments, run the chosen families, write the results."""
    parser = argparse.ArgumentParser(prog='python -m bench.run',
                                     description=__doc__.split('\n')[1])
    parser.add_argument('--quick', action='store_true', help='under two minutes: N up to 1e4')
    parser.add_argument('--only', default=','.join(FAMILIES),
                        help='comma-separated families to run (default: all)')
    parser.add_argument('--no-write', action='store_true', help='print, do not write results')
    parser.add_argument('--tum', default=str(datasets.TUM_FILE), help='TUM ground-truth file')
    parser.add_argument('--out', default=str(RESULTS), help='results directory')
    parser.add_argument('--core', metavar='DIR',
                        help='import orientation_planner from DIR instead (a candidate patch); '
                             'the results then say which one was measured')
    args = parser.parse_args(argv)
    if args.core:
        sys.path.insert(0, str(Path(args.core).resolve()))
    chosen = [f.strip() for f in args.only.split(',') if f.strip()]
    unknown = set(chosen) - set(FAMILIES)
    if unknown:
        parser.error(f'unknown families {sorted(unknown)}; choose from {", ".join(FAMILIES)}')

    started = time.perf_counter()

    def log(text):
        print(f'[{time.perf_counter() - started:6.1f}s] {text}', flush=True)

    methods, packages = peers.all_methods()
    import orientation_planner
    core = str(Path(orientation_planner.__file__).resolve().parent)
    log(f'orientation_planner from {core}')
    for name, status in packages.items():
        if not status['available']:
            log(f'peer {name} UNAVAILABLE: {status["reason"]}')
    available = [m for m in methods if m.available]
    data = {'quick': args.quick, 'started': time.strftime('%Y-%m-%d %H:%M:%S %z'),
            'machine': machine(), 'versions': versions(packages), 'packages': packages,
            'core': core, 'load_average_start': _load(),
            'methods': [m.summary() for m in methods]}
    if 'speed' in chosen:
        log('speed')
        data['speed'] = speed.run(available, args.quick, log)
    if 'smoothness' in chosen:
        log('smoothness')
        data['smoothness'] = smoothness.run(available, args.quick, log)
    if 'real_motion' in chosen:
        log('real motion')
        if Path(args.tum).exists():
            data['real_motion'] = real_motion.run(available, args.quick, log, path=args.tum)
        else:
            data['real_motion'] = {'error': f'{args.tum} not found'}
            log(f'real motion skipped: {args.tum} not found')
    data['seconds'] = time.perf_counter() - started
    data['load_average_end'] = _load()
    if args.no_write:
        print(report.markdown(data))
    else:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        written = report.write(data, out)
        readme = Path(__file__).resolve().parent / 'README.md'
        if (out.resolve() == RESULTS and not args.quick and set(chosen) == set(FAMILIES)
                and not args.core and report.update_readme(data, readme)):
            written.append(readme)
        log('wrote ' + ', '.join(str(p) for p in written))
    log(f'done in {data["seconds"]:.1f} s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
