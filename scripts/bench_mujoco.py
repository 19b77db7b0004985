#!/usr/bin/env python3
"""Side-by-side baseline for `alam bench sim`: MuJoCo (pip install mujoco) stepping the
published Go1 model (MuJoCo Menagerie) standing under the same PD (kp 28, kv 0.7) at
dt 0.005 s on one thread. Visual meshes are dropped (they are not in the repository and do
not take part in the physics); a floor plane is added.

Usage: python3 scripts/bench_mujoco.py ../shared/reference/go1_mujoco_menagerie.xml [--seconds 20] [--repeats 5]
Prints the median physics steps/s and the trunk height after the run.
"""
import argparse
import re
import statistics
import time

import mujoco

ap = argparse.ArgumentParser()
ap.add_argument("xml")
ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per repeat")
ap.add_argument("--repeats", type=int, default=5)
ap.add_argument("--json", action="store_true")
args = ap.parse_args()

xml = open(args.xml).read()
xml = re.sub(r"<mesh [^>]*/>", "", xml)
xml = re.sub(r'<geom class="visual"[^>]*/>', "", xml)
xml = xml.replace('meshdir="assets" ', "")
xml = xml.replace('<position kp="100"', '<position kp="28" kv="0.7"')
xml = xml.replace("<worldbody>", '<worldbody>\n    <geom name="floor" type="plane" size="0 0 0.05"/>', 1)
xml = xml.replace('<option cone="elliptic" impratio="100"/>', '<option cone="elliptic" impratio="100" timestep="0.005"/>')

model = mujoco.MjModel.from_xml_string(xml)
data = mujoco.MjData(model)
steps = int(round(args.seconds / model.opt.timestep))
rates = []
for _ in range(args.repeats):
    mujoco.mj_resetDataKeyframe(model, data, 0)
    data.ctrl[:] = data.qpos[7:]
    t0 = time.perf_counter()
    mujoco.mj_step(model, data, nstep=steps)
    rates.append(steps / (time.perf_counter() - t0))
median = statistics.median(rates)
if args.json:
    import json
    print(json.dumps({"mujoco": mujoco.__version__, "physics_steps_per_s": median, "trunk_height": float(data.qpos[2])}))
else:
    print(f"MuJoCo {mujoco.__version__}: {median:.0f} physics steps/s on one thread "
          f"(median of {args.repeats} × {steps} steps); trunk height after {args.seconds} s: {data.qpos[2]:.3f} m")
