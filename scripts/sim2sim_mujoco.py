#!/usr/bin/env python3
"""Sim-to-sim (the paper's §4.1 step, unitree_rl_gym's `deploy_mujoco`): an alam export driven in
MuJoCo from the export folder alone, running the experiments of `alam eval` and writing a
`results.json` with the same keys, for `alam eval --compare`.

Everything the loop needs comes from the export's policy.json (observation terms and their
definitions, scales, joint order, default pose, PD gains, decimation, the leg selection and
hand-over rules, the command mapping); the ONNX graphs hold the normalisers and the locomotion
policy's observation history. Nothing here reads alam's source or its run folder, so what this
script gets right a deployer gets right from the same file.

Two robots:
  --model urdf  (default) alam's own assets/go1.urdf loaded by MuJoCo's URDF parser: the same
                bodies, inertias, collision shapes, joint limits and effort limits as alam's
                rapier world, another engine. A free joint and a floor are added; contacts only
                robot–floor (as in alam); friction 0.8 (alam's nominal); PD as position
                actuators kp/kd from policy.json, clipped to the URDF effort limits.
  --model mjcf  a second opinion: MuJoCo Menagerie's `unitree_go1/go1.xml` (BSD-3-Clause,
                https://github.com/google-deepmind/mujoco_menagerie), whose joints carry the
                damping, armature and friction loss of Unitree's public model and whose
                collision shapes are its own. Pass its path with --mjcf (nothing is downloaded;
                the meshes are not needed: visual geoms are dropped). Its PD gains are replaced
                by policy.json's.

Experiments (`--experiment`, comma-separated), as `alam eval` runs them on nominal envs:
  locomotion  the locomotion policy alone: three-leg episodes with the manipulation leg
              scripted as in training (hold its stance, then minimum-jerk moves to goals in its
              own quadrant of the reach sphere), evenly over FR, FL, RR, RL, and four-leg
              episodes; commands uniform in the training ranges, resampled every
              --command-resample-seconds, every fourth episode of each set with zero command.
  tracking    §4.3: goals x, y in [−5, 5] m, z in [0.2, 0.5] m; the error is the mean
              foot–goal distance over the window after the settling time.
  shuttle     §4.4.1: touch goals 2 m ahead and behind alternately, 10 touches.
The scripted leg of the locomotion experiment is a training device, not part of a deployment,
so its settings are not in policy.json: they are alam's defaults (SCRIPTED_LEG below) and its
inverse kinematics uses the Go1's link lengths (0.213 m) and thigh offset (0.08 m).
With --goals-from RESULTS.json (alam's own eval of the same run) tracking uses exactly alam's
goals; otherwise it draws its own from the same distribution.

Usage:
  python3 scripts/sim2sim_mujoco.py EXPORT_DIR --out mujoco.json [--model urdf|mjcf] [--mjcf PATH]
      [--experiment locomotion,tracking,shuttle] [--goals-from RUN/eval/results.json]
      [--tracking-goals 2000] [--locomotion-episodes 256] [--four-leg-episodes 64] [--seconds S]
"""
import argparse
import json
import math
import os
import re
import sys
import time
import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import onnxruntime as ort

LEGS = ["FR", "FL", "RR", "RL"]
PARTS = ["hip", "thigh", "calf"]
FOOT_OFFSET = np.array([0.0, 0.0, -0.213])  # the foot point in the calf frame (both models)
FRICTION = 0.8  # alam's nominal foot–ground friction (REFERENCE.md §1)

# alam's training settings of the scripted leg and the commands (configs/default.toml; the
# Rust defaults of `task.scripted_leg` and `task.command_resample_seconds`).
SCRIPTED_LEG = {
    "move_seconds": (0.8, 2.5),
    "reach_fraction": 0.9,
    "min_z": -0.2,
    "hold_seconds": (0.5, 2.0),
    "own_quadrant": True,
    "soft_joint_limit": 0.95,
}


# ---------------------------------------------------------------------------------------------
# The robot in MuJoCo
# ---------------------------------------------------------------------------------------------


def urdf_spec(path, policy):
    """alam's URDF as an MjSpec: a free trunk, a floor, robot–floor contacts, PD actuators."""
    text = open(path).read()
    compiler = '<mujoco><compiler fusestatic="false" discardvisual="true"/></mujoco>'
    text = re.sub(r"(<robot[^>]*>)", r"\1" + compiler, text, count=1)
    spec = mujoco.MjSpec.from_string(text)
    spec.body("trunk").add_freejoint()
    for g in spec.geoms:
        g.contype, g.conaffinity, g.condim = 2, 0, 3
        g.friction = [FRICTION, 0.005, 0.0001]
    floor = spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05], name="floor")
    floor.contype, floor.conaffinity, floor.friction = 0, 2, [FRICTION, 0.005, 0.0001]
    efforts = {j.get("name"): float(j.find("limit").get("effort")) for j in ET.parse(path).getroot().iter("joint")
               if j.find("limit") is not None}
    kp, kd = policy["pd_gains"]["kp"], policy["pd_gains"]["kd"]
    for name in policy["joint_names"]:
        a = spec.add_actuator(name=name, target=name + "_joint", trntype=mujoco.mjtTrn.mjTRN_JOINT)
        a.set_to_position(kp=kp, kv=kd)
        a.forcelimited, a.forcerange = True, [-efforts[name + "_joint"], efforts[name + "_joint"]]
    return spec


def mjcf_spec(path, policy, joint_dynamics=True):
    """Menagerie's Go1 (its joint damping, armature, friction loss, collision shapes) with
    policy.json's PD gains, no meshes, and a floor; without `joint_dynamics` the joints' damping,
    armature and friction loss are zeroed (as alam's URDF has them), to tell their share of a
    gap from the shapes' and contacts'."""
    text = open(path).read()
    text = re.sub(r"<mesh [^>]*/>", "", text)
    text = re.sub(r'<geom class="visual"[^>]*/>', "", text)
    text = text.replace('meshdir="assets" ', "")
    spec = mujoco.MjSpec.from_string(text)
    floor = spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05], name="floor")
    floor.friction = [FRICTION, 0.005, 0.0001]
    kp, kd = policy["pd_gains"]["kp"], policy["pd_gains"]["kd"]
    if not joint_dynamics:
        for j in spec.joints:
            j.damping, j.armature, j.frictionloss = [0.0, 0.0, 0.0], 0.0, 0.0
    for a in spec.actuators:
        forcerange = list(a.forcerange)
        a.set_to_position(kp=kp, kv=kd)
        a.forcelimited, a.forcerange = True, forcerange
        a.ctrllimited = False
    return spec


class Robot:
    """The compiled model and the indices the observations and the fall rule need."""

    def __init__(self, kind, path, policy, joint_dynamics=True):
        spec = urdf_spec(path, policy) if kind == "urdf" else mjcf_spec(path, policy, joint_dynamics)
        spec.option.timestep = policy["sim_dt"]
        spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
        self.model = m = spec.compile()
        self.kind, self.path, self.joint_dynamics = kind, path, joint_dynamics
        body = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n)
        joint = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)
        names = policy["joint_names"]
        self.qadr = np.array([m.jnt_qposadr[joint(n + "_joint")] for n in names])
        self.dadr = np.array([m.jnt_dofadr[joint(n + "_joint")] for n in names])
        self.act = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in names])
        if (self.qadr < 0).any() or (self.act < 0).any():
            raise SystemExit(f"{path}: the model lacks a joint or actuator of policy.json's joint_names")
        self.trunk = body("trunk")
        self.calf = [body(f"{leg}_calf") for leg in LEGS]
        floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
        self.floor = floor
        # Geom → what it is: 0 trunk, 1 thigh (falls), 2 + l foot l; calf and hip geoms: -1.
        self.geom_role = np.full(m.ngeom, -1)
        for g in range(m.ngeom):
            b = m.geom_bodyid[g]
            if g == floor:
                continue
            if b == self.trunk:
                self.geom_role[g] = 0
            elif b in [body(f"{leg}_thigh") for leg in LEGS]:
                self.geom_role[g] = 1
            elif m.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE:
                # The foot sphere: on the calf (Menagerie) or its fixed foot link (URDF).
                for l in range(4):
                    if b == self.calf[l] or mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) == f"{LEGS[l]}_foot":
                        self.geom_role[g] = 2 + l
        for l in range(4):
            if not (self.geom_role == 2 + l).any():
                raise SystemExit(f"{path}: no foot sphere found for leg {LEGS[l]}")
        self.q_default = np.array(policy["default_joint_positions"])
        self.foot_radius = max(m.geom_size[g][0] for g in range(m.ngeom) if self.geom_role[g] >= 2)
        self.decimation = policy["decimation"]
        # Soft joint limits of the scripted leg (the URDF range shrunk about its middle).
        rng = np.array([m.jnt_range[joint(n + "_joint")] for n in names])
        mid, half = rng.mean(axis=1), 0.5 * (rng[:, 1] - rng[:, 0]) * SCRIPTED_LEG["soft_joint_limit"]
        self.soft_limits = np.stack([mid - half, mid + half], axis=1)

    def describe(self):
        return {"kind": self.kind if self.joint_dynamics else f"{self.kind} without joint damping, armature, friction loss",
                "path": self.path, "engine": f"mujoco {mujoco.__version__}",
                "timestep_s": float(self.model.opt.timestep), "integrator": "implicitfast"}


class Env:
    """One robot in its own MjData: reset to the default pose, PD targets, state read-out."""

    def __init__(self, robot):
        self.r, self.d = robot, mujoco.MjData(robot.model)
        self.f6 = np.zeros(6)

    def reset(self):
        r, d = self.r, self.d
        mujoco.mj_resetData(r.model, d)
        d.qpos[2] = 1.0
        d.qpos[3:7] = [1, 0, 0, 0]
        d.qpos[r.qadr] = r.q_default
        mujoco.mj_kinematics(r.model, d)
        lowest = min(self.foot_world(l)[2] for l in range(4)) - r.foot_radius
        d.qpos[2] -= lowest
        d.ctrl[r.act] = r.q_default
        mujoco.mj_forward(r.model, d)
        self.read()

    def foot_world(self, l):
        d, c = self.d, self.r.calf[l]
        return d.xpos[c] + d.xmat[c].reshape(3, 3) @ FOOT_OFFSET

    def step(self, targets):
        r, d = self.r, self.d
        d.ctrl[r.act] = targets
        mujoco.mj_step(r.model, d, nstep=r.decimation)
        self.read()

    def read(self):
        """The state after a step: trunk pose and velocities, joints, feet, contacts."""
        r, d = self.r, self.d
        self.R = d.xmat[r.trunk].reshape(3, 3).copy()
        self.base_pos = d.xpos[r.trunk].copy()
        self.lin_vel_base = self.R.T @ d.qvel[0:3]
        self.ang_vel_base = d.qvel[3:6].copy()  # a free joint's angular velocity is in its body frame
        self.q = d.qpos[r.qadr].copy()
        self.qd = d.qvel[r.dadr].copy()
        self.feet_world = np.array([self.foot_world(l) for l in range(4)])
        self.feet_base = (self.feet_world - self.base_pos) @ self.R
        self.com = d.subtree_com[r.trunk].copy()
        foot_force, body_contact = np.zeros(4), False
        for i in range(d.ncon):
            g1, g2 = d.contact.geom1[i], d.contact.geom2[i]
            if r.floor not in (g1, g2):
                continue
            role = r.geom_role[g2 if g1 == r.floor else g1]
            if role == -1:
                continue
            mujoco.mj_contactForce(r.model, d, i, self.f6)
            normal = abs(self.f6[0])
            if role >= 2:
                foot_force[role - 2] += normal
            elif normal > 1.0:
                body_contact = True
        self.foot_contact = (foot_force > 1.0).astype(np.float64)
        roll = math.atan2(self.R[2, 1], self.R[2, 2])
        pitch = -math.asin(max(-1.0, min(1.0, self.R[2, 0])))
        self.fallen = abs(roll) > 1.0 or abs(pitch) > 1.0 or body_contact


# ---------------------------------------------------------------------------------------------
# The exported policies and their observations
# ---------------------------------------------------------------------------------------------


class Policies:
    """The two ONNX graphs and their observation layouts, checked against the test vectors."""

    def __init__(self, export):
        self.export = export
        self.json = p = json.load(open(os.path.join(export, "policy.json")))
        if p.get("format") != "alam-policy-1":
            raise SystemExit(f"{export}/policy.json: format {p.get('format')!r}, expected 'alam-policy-1'")
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = 1
        load = lambda f: ort.InferenceSession(os.path.join(export, f), opts, providers=["CPUExecutionProvider"])
        self.loco = load(p["locomotion"]["onnx"])
        self.manip = load(p["manipulation"]["onnx"]) if "manipulation" in p else None
        self.loco_terms = p["locomotion"]["observation"]["terms"]
        self.manip_terms = p["manipulation"]["observation"]["terms"] if self.manip else None
        self.history_length = p["locomotion"]["history_length"]
        self.dt = p["decimation"] * p["sim_dt"]  # the policy step, s
        self.loco_size = sum(t["size"] for t in self.loco_terms)
        self.check_test_vectors()

    def check_test_vectors(self):
        p = self.json["locomotion"]
        for key in ("test_vector", "test_vector_recorded"):
            tv = p.get(key)
            if not tv:
                continue
            obs = np.array(tv["obs"], dtype=np.float32)[None]
            h = tv["history"]
            hist = (np.zeros((1, self.history_length, self.loco_size), np.float32) if h == "zeros"
                    else np.array(h, np.float32).reshape(1, self.history_length, self.loco_size))
            out = self.loco.run(["actions"], {"obs": obs, "history": hist})[0][0]
            err = float(np.abs(out - np.array(tv["actions"])).max())
            if err > 1e-3:
                raise SystemExit(f"locomotion.onnx: {key} off by {err:.2e} (onnxruntime vs alam)")
        if self.manip:
            tv = self.json["manipulation"]["test_vector"]
            out = self.manip.run(["actions"], {"obs": np.array(tv["obs"], np.float32)[None]})[0][0]
            err = float(np.abs(out - np.array(tv["actions"])).max())
            if err > 1e-3:
                raise SystemExit(f"manipulation.onnx: test_vector off by {err:.2e} (onnxruntime vs alam)")

    def walk(self, obs, history):
        actions, history = self.loco.run(["actions", "next_history"], {"obs": obs, "history": history})
        return actions.astype(np.float64), history

    def act(self, obs):
        return self.manip.run(["actions"], {"obs": obs})[0].astype(np.float64)


def write_obs(terms, values, out):
    """Concatenates scale · value for each term of the layout (no noise: eval)."""
    k = 0
    for t in terms:
        v = values.get(t["name"])
        if v is None:
            raise SystemExit(f"policy.json: observation term {t['name']!r} is not one this script writes")
        n = t["size"]
        out[k:k + n] = np.asarray(v, dtype=np.float64).reshape(n) * np.array(t["scale"])
        k += n
    return out


def proprioception(env, q_default):
    return {
        "projected_gravity": env.R.T @ np.array([0.0, 0.0, -1.0]),
        "base_ang_vel": env.ang_vel_base,
        "joint_pos": env.q - q_default,
        "joint_vel": env.qd,
        "foot_contact": env.foot_contact,
        "foot_pos_base": env.feet_base.reshape(12),
    }


def legs_mask(manipulation_leg):
    """ℓ per leg (1 locomotion, 0 manipulation) and the per-joint action mask."""
    ell = np.array([0.0 if l == manipulation_leg else 1.0 for l in range(4)])
    return ell, np.repeat(ell, 3)


# ---------------------------------------------------------------------------------------------
# Leg kinematics (the Go1's chain, as policy.json's hip positions and reach give it)
# ---------------------------------------------------------------------------------------------


class Leg:
    """Hip position, thigh offset and link lengths of leg l; analytic inverse kinematics."""

    def __init__(self, policy, l):
        self.hip = np.array(policy["hip_positions_base_m"][l])
        self.reach = policy["max_reach_m"][l]
        # The projected goal's sphere (exports before it was a key: the straight-leg reach).
        self.sphere = policy.get("reach_sphere_radius_m", policy["max_reach_m"])[l]
        self.d = 0.08 if l % 2 == 1 else -0.08  # thigh offset, + left
        self.l1 = self.l2 = 0.213

    def inverse_kinematics(self, foot):
        p = foot - self.hip
        z_leg = -math.sqrt(max(p[1] ** 2 + p[2] ** 2 - self.d ** 2, 1e-8))
        q1 = math.atan2(p[2], p[1]) - math.atan2(z_leg, self.d)
        x, z = p[0], z_leg
        l1, l2 = self.l1, self.l2
        r = min(max(math.hypot(x, z), 1e-6), l1 + l2 - 1e-6)
        r = max(r, abs(l1 - l2) + 1e-6)
        q3 = -math.acos(max(-1.0, min(1.0, (r * r - l1 * l1 - l2 * l2) / (2 * l1 * l2))))
        q2 = math.atan2(-x, -z) - math.atan2(l2 * math.sin(q3), l1 + l2 * math.cos(q3))
        q1 = q1 - 2 * math.pi * math.floor((q1 + math.pi) / (2 * math.pi))
        return np.array([q1, q2, q3])


class ScriptedLeg:
    """The manipulation leg's motion in stage 1 (alam-task's scripted.rs, as trained): hold the
    stance, then minimum-jerk moves in joint space to goals in the leg's own quadrant of its
    reach sphere (IK clamped to the soft limits)."""

    def __init__(self, leg, limits, q, rng):
        self.leg, self.limits, self.rng = leg, limits, rng
        self.q_from = self.q_to = np.clip(q, limits[:, 0], limits[:, 1])
        self.elapsed, self.duration = 0.0, rng.uniform(*SCRIPTED_LEG["hold_seconds"])

    def goal(self):
        r = self.leg.reach * SCRIPTED_LEG["reach_fraction"]
        hip = self.leg.hip
        while True:
            p = self.rng.uniform(-1.0, 1.0, 3)
            g = hip + p * r
            own = g[0] * hip[0] >= 0 and g[1] * hip[1] >= 0
            if np.linalg.norm(p) <= 1.0 and g[2] >= SCRIPTED_LEG["min_z"] and own:
                return g

    def step(self, dt):
        self.elapsed += dt
        if self.elapsed >= self.duration:
            self.q_from = self.q_to
            q = self.leg.inverse_kinematics(self.goal())
            self.q_to = np.clip(q, self.limits[:, 0], self.limits[:, 1])
            self.elapsed, self.duration = 0.0, self.rng.uniform(*SCRIPTED_LEG["move_seconds"])
        s = min(max(self.elapsed / max(self.duration, 1e-6), 0.0), 1.0)
        blend = s ** 3 * (10 - 15 * s + 6 * s * s)
        return np.clip(self.q_from + (self.q_to - self.q_from) * blend, self.limits[:, 0], self.limits[:, 1])


# ---------------------------------------------------------------------------------------------
# Experiments
# ---------------------------------------------------------------------------------------------


HEADINGS = ["forward", "backward", "sideways"]


def heading(v):
    """The command's heading class (alam's: within 45° of +x, −x, ±y), None below 0.3 m/s."""
    if math.hypot(v[0], v[1]) < 0.3:
        return None
    return (0 if v[0] > 0 else 1) if abs(v[0]) >= abs(v[1]) else 2


def by_heading(eps, k):
    steps = sum(e["heading_steps"][k] for e in eps)
    return sum(e["heading"][k] for e in eps) / steps if steps else None


def run_locomotion(robot, pol, args, rng):
    """Stage 1's eval: the locomotion policy alone, three legs (scripted leg) and four."""
    p = pol.json
    dt = pol.dt
    steps, settle = round(args.seconds / dt), round(1.0 / dt) - 1
    ranges = p["command_ranges"]
    alpha = p["action_scale"]
    legs = [Leg(p, l) for l in range(4)]
    plan = [(k % 4, (k // 4) % 4 == 0) for k in range(args.locomotion_episodes)]
    plan += [(None, k % 4 == 0) for k in range(args.four_leg_episodes)]

    def command(zero):
        if zero:
            return np.zeros(3)
        return np.array([rng.uniform(*ranges[k]) for k in ("lin_vel_x", "lin_vel_y", "yaw_rate")])

    episodes = []
    for first in range(0, len(plan), args.batch):
        chunk = plan[first:first + args.batch]
        n = len(chunk)
        envs = [Env(robot) for _ in range(n)]
        for e in envs:
            e.reset()
        scripts = [None if leg is None else
                   ScriptedLeg(legs[leg], robot.soft_limits[3 * leg:3 * leg + 3], e.q[3 * leg:3 * leg + 3], rng)
                   for e, (leg, _) in zip(envs, chunk)]
        cmds = [command(zero) for _, zero in chunk]
        timers = [0.0] * n
        last = np.zeros((n, 12))
        hist = np.zeros((n, pol.history_length, pol.loco_size), np.float32)
        obs = np.zeros((n, pol.loco_size), np.float32)
        eps = [{"leg": leg, "zero": zero, "fell": False, "steps": 0, "tracked": 0, "lin": 0.0, "yaw": 0.0,
                "drift": 0.0, "com0": e.com[:2].copy(), "running": True, "heading": [0.0] * 3,
                "heading_steps": [0] * 3} for e, (leg, zero) in zip(envs, chunk)]
        for step in range(steps):
            for i, e in enumerate(envs):
                ell, _ = legs_mask(chunk[i][0])
                v = proprioception(e, robot.q_default)
                v.update(leg_state=ell, base_command=cmds[i], last_action=last[i])
                write_obs(pol.loco_terms, v, obs[i])
            actions, hist = pol.walk(obs, hist)
            for i, e in enumerate(envs):
                ep = eps[i]
                if not ep["running"]:
                    continue
                leg = chunk[i][0]
                _, mask = legs_mask(leg)
                a = actions[i] * mask
                last[i] = a
                targets = alpha * a + robot.q_default * mask
                if leg is not None:
                    targets[3 * leg:3 * leg + 3] = scripts[i].step(dt)
                c = cmds[i]
                e.step(targets)
                ep["steps"] = step + 1
                if e.fallen:
                    ep["fell"], ep["running"] = True, False
                    continue
                ep["drift"] += float(np.linalg.norm(e.com[:2] - ep["com0"]))
                if step >= settle:
                    err = float(np.linalg.norm(c[:2] - e.lin_vel_base[:2]))
                    ep["lin"] += err
                    h = heading(c[:2])
                    if h is not None:
                        ep["heading"][h] += err
                        ep["heading_steps"][h] += 1
                    ep["yaw"] += abs(c[2] - e.ang_vel_base[2])
                    ep["tracked"] += 1
                timers[i] += dt
                if timers[i] >= args.command_resample_seconds:
                    timers[i], cmds[i] = 0.0, command(chunk[i][1])
            if not any(ep["running"] for ep in eps):
                break
        episodes += eps
        print(f"  locomotion: {len(episodes)}/{len(plan)} episodes", file=sys.stderr)

    def summarize(eps):
        n = len(eps)
        falls = sum(e["fell"] for e in eps)
        tracked = sum(e["tracked"] for e in eps)
        zero = [e for e in eps if e["zero"] and e["steps"] > 0]
        return {
            "episodes": n,
            "falls": falls,
            "fall_rate": falls / max(n, 1),
            "mean_survival_s": sum(e["steps"] for e in eps) * dt / max(n, 1),
            "lin_vel_error_mps": sum(e["lin"] for e in eps) / tracked if tracked else None,
            "yaw_rate_error_radps": sum(e["yaw"] for e in eps) / tracked if tracked else None,
            "com_drift_m": sum(e["drift"] / e["steps"] for e in zero) / len(zero) if zero else None,
            "lin_vel_error_by_heading": {name: by_heading(eps, k) for k, name in enumerate(HEADINGS)},
        }

    three = [e for e in episodes if e["leg"] is not None]
    result = {"actor": "student: locomotion.onnx (adaptation module inside)", "three_leg": summarize(three),
              "four_leg": summarize([e for e in episodes if e["leg"] is None])}
    result["three_leg"]["by_leg"] = {LEGS[l]: summarize([e for e in three if e["leg"] == l]) for l in range(4)}
    return result


class Pedipulation:
    """A batch of envs under both policies, with policy.json's leg selection, stance hold,
    hand-over and command mapping (the deployed task)."""

    def __init__(self, robot, pol, goals):
        p = pol.json
        self.robot, self.pol, self.p = robot, pol, p
        self.dt = pol.dt
        self.alpha = p["action_scale"]
        self.legs = [Leg(p, l) for l in range(4)]
        self.hold, self.back = p["manipulation_hold_seconds"], p["manipulation_return_seconds"]
        self.hysteresis, self.limit = p["leg_hysteresis_m"], p.get("manipulation_command_limit", 0.0)
        selection = p.get("leg_selection")
        if selection == "nearest":
            self.fixed_leg = None
        elif isinstance(selection, dict) and selection.get("fixed") in LEGS:
            self.fixed_leg = LEGS.index(selection["fixed"])  # the Pedipulate baseline
        else:
            raise SystemExit(f"policy.json: leg_selection {selection!r}: expected 'nearest' or {{'fixed': LEG}}")
        if p.get("command_slew_seconds", 0.0) > 0:
            raise SystemExit("policy.json: command_slew_seconds > 0 is not written here")
        self.goal_cap = p.get("observed_goal_max_distance_m", 0.0)
        n = len(goals)
        self.envs = [Env(robot) for _ in range(n)]
        for e in self.envs:
            e.reset()
        self.goal = [np.array(g, dtype=np.float64) for g in goals]
        self.selected = [None] * n  # the selector's current leg (hysteresis)
        self.leg = [None] * n
        self.role = [0.0] * n
        self.returning = [None] * n  # (from targets, seconds)
        self.target = [np.zeros(3)] * n
        self.command = [np.zeros(3)] * n
        self.last_mc = np.zeros((n, 6))
        self.last_loco = np.zeros((n, 12))
        self.hist = np.zeros((n, pol.history_length, pol.loco_size), np.float32)
        self.mobs = np.zeros((n, sum(t["size"] for t in pol.manip_terms)), np.float32)
        self.lobs = np.zeros((n, pol.loco_size), np.float32)
        self.done = [False] * n
        for i in range(n):
            self.set_goal(i, self.goal[i])

    def goal_base(self, i):
        e = self.envs[i]
        return e.R.T @ (self.goal[i] - e.base_pos)

    def observed_goal(self, g):
        """G_B as observed: its horizontal part capped at observed_goal_max_distance_m (> 0)."""
        h = math.hypot(g[0], g[1])
        if self.goal_cap <= 0 or h <= self.goal_cap:
            return g
        k = self.goal_cap / h
        return np.array([g[0] * k, g[1] * k, g[2]])

    def select(self, i):
        if self.fixed_leg is not None:
            self.selected[i] = self.fixed_leg
            return self.fixed_leg
        g = self.goal_base(i)
        dist = [np.linalg.norm(self.legs[l].hip - g) for l in range(4)]
        nearest = int(np.argmin(dist))
        c = self.selected[i]
        leg = c if c is not None and dist[nearest] > dist[c] - self.hysteresis else nearest
        self.selected[i] = leg
        return leg

    def take_role(self, i, leg):
        self.leg[i], self.role[i], self.returning[i] = leg, 0.0, None
        self.target[i] = self.envs[i].q[3 * leg:3 * leg + 3].copy()

    def update_leg(self, i, dt):
        leg = self.select(i)
        r = self.returning[i]
        if r is not None:
            if leg == self.leg[i]:
                self.returning[i] = None
            else:
                r[1] += dt
                if r[1] >= self.back:
                    self.take_role(i, leg)
        elif leg == self.leg[i]:
            pass
        elif self.back > 0 and self.leg[i] is not None and self.role[i] > self.hold:
            self.returning[i] = [self.target[i].copy(), 0.0]
        else:
            self.take_role(i, leg)

    def set_goal(self, i, goal):
        self.goal[i] = np.array(goal, dtype=np.float64)
        self.selected[i] = None
        self.update_leg(i, 0.0)

    def foot_distance(self, i):
        return float(np.linalg.norm(self.envs[i].feet_world[self.leg[i]] - self.goal[i]))

    def command_from_action(self, a):
        r = self.p["command_ranges"]
        ranges = [r["lin_vel_x"], r["lin_vel_y"], r["yaw_rate"]]
        norm = math.hypot(a[0], a[1])
        shrink = self.limit / norm if self.limit > 0 and norm > self.limit else 1.0
        out = np.zeros(3)
        for k in range(3):
            half = 0.5 * max(abs(ranges[k][1] - ranges[k][0]), 1e-7)
            out[k] = min(max((a[k] * shrink if k < 2 else a[k]) * half, ranges[k][0]), ranges[k][1])
        return out

    def step(self):
        """One policy step of every env still running."""
        robot, pol = self.robot, self.pol
        live = [i for i in range(len(self.envs)) if not self.done[i]]
        for i in live:
            e, l = self.envs[i], self.leg[i]
            ell, _ = legs_mask(l)
            g = self.goal_base(i)
            leg = self.legs[l]
            d = g - leg.hip
            gp = g if np.linalg.norm(d) <= leg.sphere else leg.hip + d * (leg.sphere / np.linalg.norm(d))
            v = proprioception(e, robot.q_default)
            v.update(goal_base=self.observed_goal(g), projected_goal_base=gp, leg_state=ell, manipulation_foot_base=e.feet_base[l],
                     last_action=self.last_mc[i])
            write_obs(pol.manip_terms, v, self.mobs[i])
        a_mc = pol.act(self.mobs)
        for i in live:
            e, l = self.envs[i], self.leg[i]
            self.last_mc[i] = a_mc[i]
            self.command[i] = self.command_from_action(a_mc[i, 3:6])
            q_man = e.q[3 * l:3 * l + 3]
            r = self.returning[i]
            if r is not None:
                stance = robot.q_default[3 * l:3 * l + 3]
                u = min(max(r[1] / self.back, 0.0), 1.0)
                u = u * u * (3 - 2 * u)
                self.target[i] = r[0] + (stance - r[0]) * u
            elif self.role[i] >= self.hold:
                self.target[i] = self.alpha * a_mc[i, 0:3] + q_man
            ell, _ = legs_mask(l)
            v = proprioception(e, robot.q_default)
            v.update(leg_state=ell, base_command=self.command[i], last_action=self.last_loco[i])
            write_obs(pol.loco_terms, v, self.lobs[i])
        a_loc, self.hist = pol.walk(self.lobs, self.hist)
        for i in live:
            e, l = self.envs[i], self.leg[i]
            _, mask = legs_mask(l)
            self.last_loco[i] = a_loc[i] * mask
            self.role[i] += self.dt
            targets = (self.alpha * a_loc[i] + robot.q_default) * mask
            targets[3 * l:3 * l + 3] += self.target[i]
            e.step(targets)
            if e.fallen:
                self.done[i] = True
                continue
            self.update_leg(i, self.dt)
        return live


def tracking_goals(args, rng):
    if args.goals_from:
        tracking = json.load(open(args.goals_from)).get("tracking")
        if not tracking:
            raise SystemExit(f"--goals-from {args.goals_from}: no tracking experiment in it")
        trials = tracking["trials"]
        return [t["goal"] for t in trials][: args.tracking_goals]
    return [[rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(0.2, 0.5)] for _ in range(args.tracking_goals)]


def run_tracking(robot, pol, args, rng):
    """§4.3: the mean foot–goal distance over [14, 15] s after the start, per goal."""
    goals = tracking_goals(args, rng)
    dt = pol.dt
    window_start, steps = round(14.0 / dt), round(15.0 / dt)
    trials = []
    for first in range(0, len(goals), args.batch):
        batch = goals[first:first + args.batch]
        sim = Pedipulation(robot, pol, batch)
        sums = [[0.0, 0] for _ in batch]
        for step in range(steps):
            for i in sim.step():
                if not sim.done[i] and step >= window_start:
                    sums[i][0] += sim.foot_distance(i)
                    sums[i][1] += 1
            if all(sim.done):
                break
        for i, g in enumerate(batch):
            err = sums[i][0] / sums[i][1] if not sim.done[i] and sums[i][1] else None
            trials.append({"goal": g, "error_m": err, "leg": LEGS[sim.leg[i]]})
        print(f"  tracking: {len(trials)}/{len(goals)} goals", file=sys.stderr)
    errors = sorted(t["error_m"] for t in trials if t["error_m"] is not None)

    def quantile(q):
        if not errors:
            return None
        x = q * (len(errors) - 1)
        lo, hi = math.floor(x), math.ceil(x)
        return errors[lo] + (errors[hi] - errors[lo]) * (x - lo)

    band = lambda z: min(max(math.floor((z - 0.2) / 0.1), 0), 2)
    by_height = []
    for b in range(3):
        e = [t["error_m"] for t in trials if band(t["goal"][2]) == b and t["error_m"] is not None]
        by_height.append({"from_m": 0.2 + 0.1 * b, "to_m": 0.3 + 0.1 * b, "goals": len(e),
                          "mean_error_m": sum(e) / len(e) if e else None})
    return {"mean_error_m": sum(errors) / len(errors) if errors else None, "median_error_m": quantile(0.5),
            "p90_error_m": quantile(0.9), "falls": sum(t["error_m"] is None for t in trials),
            "by_height": by_height, "trials": trials}


def run_shuttle(robot, pol, args):
    """§4.4.1: 10 touches of goals 2 m ahead and behind, 0.25 m up; touch within 5 cm; 120 s."""
    goals = [[2.0 if k % 2 == 0 else -2.0, 0.0, 0.25] for k in range(10)]
    dt = pol.dt
    sim = Pedipulation(robot, pol, [goals[0]])
    touches, fell = [], False
    for step in range(round(120.0 / dt)):
        sim.step()
        if sim.done[0]:
            fell = True
            break
        if sim.foot_distance(0) <= 0.05:
            touches.append({"seconds": (step + 1) * dt, "leg": LEGS[sim.leg[0]]})
            if len(touches) == len(goals):
                break
            sim.set_goal(0, goals[len(touches)])
    completed = len(touches) == len(goals)
    by_leg = [sum(t["leg"] == leg for t in touches) for leg in LEGS]
    trial = {"goals": goals, "touches": touches, "fell": fell}
    return {"mean_total_seconds": touches[-1]["seconds"] if completed else None, "completed": int(completed),
            "mean_touches": float(len(touches)), "touches_by_leg": by_leg, "trials": [trial]}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("export", help="an `alam export-weights` folder (policy.json, locomotion.onnx, manipulation.onnx)")
    ap.add_argument("--out", required=True, help="results.json to write")
    ap.add_argument("--model", choices=["urdf", "mjcf"], default="urdf")
    ap.add_argument("--urdf", default=os.path.join(os.path.dirname(__file__), "..", "assets", "go1.urdf"))
    ap.add_argument("--mjcf", help="MuJoCo Menagerie's unitree_go1/go1.xml (with --model mjcf)")
    ap.add_argument("--no-joint-dynamics", action="store_true",
                    help="with --model mjcf: zero the joints' damping, armature and friction loss")
    ap.add_argument("--experiment", default="locomotion,tracking,shuttle")
    ap.add_argument("--goals-from", help="alam's results.json of the same run: its tracking goals")
    ap.add_argument("--tracking-goals", type=int, default=2000)
    ap.add_argument("--locomotion-episodes", type=int, default=256, help="three-leg episodes")
    ap.add_argument("--four-leg-episodes", type=int, default=64)
    ap.add_argument("--seconds", type=float, default=20.0, help="locomotion episode length, s")
    ap.add_argument("--command-resample-seconds", type=float, default=10.0)
    ap.add_argument("--batch", type=int, default=64, help="envs stepped together (one ONNX call)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    experiments = [x for x in args.experiment.split(",") if x]
    unknown = set(experiments) - {"locomotion", "tracking", "shuttle"}
    if unknown:
        raise SystemExit(f"--experiment: unknown {sorted(unknown)}; expected locomotion, tracking, shuttle")
    if args.model == "mjcf" and not args.mjcf:
        raise SystemExit("--model mjcf needs --mjcf PATH (MuJoCo Menagerie's unitree_go1/go1.xml)")
    path = args.urdf if args.model == "urdf" else args.mjcf
    if not os.path.isfile(path):
        raise SystemExit(f"--{args.model}: {path} is not a file")
    if not os.path.isfile(os.path.join(args.export, "policy.json")):
        raise SystemExit(f"{args.export}: not an export folder (no policy.json)")
    pol = Policies(args.export)
    if pol.manip is None and set(experiments) - {"locomotion"}:
        raise SystemExit(f"{args.export}: no manipulation policy; run --experiment locomotion")
    if args.no_joint_dynamics and args.model != "mjcf":
        raise SystemExit("--no-joint-dynamics: only with --model mjcf (alam's URDF has none)")
    robot = Robot(args.model, path, pol.json, joint_dynamics=not args.no_joint_dynamics)
    rng = np.random.default_rng(args.seed)
    sim = robot.describe()
    results = {
        # The keys of alam's results.json (`alam eval --compare` reads this file beside alam's).
        "alam_version": f"sim2sim_mujoco.py on {pol.json.get('format')}",
        "command": " ".join(["python3"] + sys.argv),
        "policy": f"export {os.path.abspath(args.export)}",
        "simulator": f"{sim['engine']}, {sim['kind']}: {os.path.basename(sim['path'])}",
        "config": {
            "locomotion": {"episodes": args.locomotion_episodes, "four_leg_episodes": args.four_leg_episodes,
                           "seconds": args.seconds, "hand_over_episodes": 0},
            "tracking": {"goals": args.tracking_goals},
        },
        "sim2sim": {"model": sim, "scripted_leg": SCRIPTED_LEG, "goals_from": args.goals_from, "seed": args.seed,
                    "command_resample_seconds": args.command_resample_seconds},
    }
    t0 = time.time()
    for name in experiments:
        print(f"{name} …", file=sys.stderr)
        if name == "locomotion":
            results["locomotion"] = run_locomotion(robot, pol, args, rng)
        elif name == "tracking":
            results["tracking"] = run_tracking(robot, pol, args, rng)
        else:
            results["shuttle"] = run_shuttle(robot, pol, args)
    results["wall_seconds"] = time.time() - t0
    tmp = args.out + ".tmp"
    with open(tmp, "w") as f:
        json.dump(results, f, indent=1)
    os.replace(tmp, args.out)
    if "locomotion" in results:
        for k in ("three_leg", "four_leg"):
            v = results["locomotion"][k]
            print(f"locomotion {k}: fall rate {v['fall_rate']:.3f} ({v['falls']}/{v['episodes']}), "
                  f"|v_xy error| {v['lin_vel_error_mps']} m/s, yaw-rate error {v['yaw_rate_error_radps']} rad/s")
    if "tracking" in results:
        t = results["tracking"]
        print(f"tracking: mean {t['mean_error_m']} m, median {t['median_error_m']} m, "
              f"{t['falls']}/{len(t['trials'])} goals ended in a fall")
    if "shuttle" in results:
        sh = results["shuttle"]
        print(f"shuttle: {sh['mean_touches']:.0f}/10 touches, time for all {sh['mean_total_seconds']} s")
    print(f"{results['wall_seconds']:.0f} s wall", file=sys.stderr)
    print(f"wrote {args.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
