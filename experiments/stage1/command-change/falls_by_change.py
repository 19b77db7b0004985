"""Falls of stage 1's one-leg sets against the size of the command change before them.

Usage: python3 falls_by_change.py [--resample-seconds S] RUN/eval/locomotion_episodes.csv [...]
(alam eval's locomotion experiment from the commit that adds this file on: the CSV's prev_*
columns). S is the run's `task.command_resample_seconds` (default 10, the paper's); with a
20 s episode only the first resample is looked at, falls in the 2.5 s after it.
"""
import argparse, csv, math
ap = argparse.ArgumentParser()
ap.add_argument('--resample-seconds', type=float, default=10.0)
ap.add_argument('csv', nargs='+')
args = ap.parse_args()
T = args.resample_seconds


def d(r):
    """‖Δv_xy‖ and |Δθ̇_yaw| of the episode's last command change."""
    dv = math.hypot(float(r['cmd_vx'])-float(r['prev_vx']), float(r['cmd_vy'])-float(r['prev_vy']))
    dy = abs(float(r['cmd_yaw'])-float(r['prev_yaw']))
    return dv, dy


for path in args.csv:
    rows = list(csv.DictReader(open(path)))
    one = [r for r in rows if r['hand_over'] == '0' and r['zero_command'] == '0']
    changed = [r for r in one if float(r['seconds']) > T]
    falls_after = [r for r in changed if r['fell'] == '1' and float(r['seconds']) < T + 2.5]
    print(path, 'one-leg-set episodes', len(one), f'past {T:g} s', len(changed), f'falls {T:g}-{T + 2.5:g} s', len(falls_after),
          'all falls', sum(r['fell'] == '1' for r in one))
    bins = [(0, 0.5), (0.5, 1.0), (1.0, 1.5), (1.5, 3.0)]
    for lo, hi in bins:
        inb = [r for r in changed if lo <= d(r)[0] < hi]
        f = [r for r in inb if r in falls_after]
        print(f'  |dv_xy| {lo}-{hi}: {len(f)}/{len(inb)}')
    for lo, hi in [(0, 0.5), (0.5, 1.0), (1.0, 2.1)]:
        inb = [r for r in changed if lo <= d(r)[1] < hi]
        f = [r for r in inb if r in falls_after]
        print(f'  |dyaw| {lo}-{hi}: {len(f)}/{len(inb)}')
    for r in falls_after:
        print('   fall', r['leg'], r['seconds'], 'prev', r['prev_vx'], r['prev_vy'], r['prev_yaw'], '-> new', r['cmd_vx'], r['cmd_vy'], r['cmd_yaw'], 'dv %.2f dyaw %.2f' % d(r))
