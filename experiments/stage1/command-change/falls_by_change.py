"""Falls of stage 1's one-leg sets against the size of the 10 s command change before them.

Usage: python3 falls_by_change.py RUN/eval/locomotion_episodes.csv [...] (alam eval's
locomotion experiment from the commit that adds this file on: the CSV's prev_* columns).
"""
import csv, sys, math
for path in sys.argv[1:]:
    rows = list(csv.DictReader(open(path)))
    one = [r for r in rows if r['hand_over'] == '0' and r['zero_command'] == '0']
    def d(r):
        dv = math.hypot(float(r['cmd_vx'])-float(r['prev_vx']), float(r['cmd_vy'])-float(r['prev_vy']))
        dy = abs(float(r['cmd_yaw'])-float(r['prev_yaw']))
        return dv, dy
    changed = [r for r in one if float(r['seconds']) > 10.0]
    falls_after = [r for r in changed if r['fell'] == '1' and float(r['seconds']) < 12.5]
    print(path, 'one-leg-set episodes', len(one), 'past 10 s', len(changed), 'falls 10-12.5 s', len(falls_after),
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
