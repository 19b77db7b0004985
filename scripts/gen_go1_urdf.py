#!/usr/bin/env python3
"""Writes assets/go1.urdf from the figures in shared/REFERENCE.md section 1 (newer Go1 generation).

Run from the repository root: python3 scripts/gen_go1_urdf.py > assets/go1.urdf
"""
LEGS = [("FR", 1, -1), ("FL", 1, 1), ("RR", -1, -1), ("RL", -1, 1)]  # name, x sign, y sign
HIP_X, HIP_Y, THIGH_Y, THIGH_L, CALF_L, FOOT_R = 0.1881, 0.04675, 0.08, 0.213, 0.213, 0.02
LIMITS = {
    "hip": (-0.863, 0.863, 23.7, 30.1),
    "thigh": (-0.686, 4.501, 23.7, 30.1),
    "calf": (-2.818, -0.888, 35.55, 20.06),
}


def inertial(mass, com, ixx, iyy, izz):
    return (f'    <inertial>\n      <origin xyz="{com[0]} {com[1]} {com[2]}" rpy="0 0 0"/>\n'
            f'      <mass value="{mass}"/>\n'
            f'      <inertia ixx="{ixx}" ixy="0" ixz="0" iyy="{iyy}" iyz="0" izz="{izz}"/>\n'
            f'    </inertial>\n')


def joint(name, kind, parent, child, xyz, axis=None, limit=None):
    s = f'  <joint name="{name}" type="{kind}">\n'
    s += f'    <origin xyz="{xyz[0]} {xyz[1]} {xyz[2]}" rpy="0 0 0"/>\n'
    s += f'    <parent link="{parent}"/>\n    <child link="{child}"/>\n'
    if axis:
        s += f'    <axis xyz="{axis[0]} {axis[1]} {axis[2]}"/>\n'
    if limit:
        lo, hi, eff, vel = limit
        s += f'    <limit lower="{lo}" upper="{hi}" effort="{eff}" velocity="{vel}"/>\n'
    return s + '  </joint>\n'


def capsule(radius, length, z):
    return (f'    <collision>\n      <origin xyz="0 0 {z}" rpy="0 0 0"/>\n'
            f'      <geometry><capsule radius="{radius}" length="{length}"/></geometry>\n'
            f'    </collision>\n')


out = ['<?xml version="1.0"?>\n',
       '<!-- Unitree Go1, written for alam from shared/REFERENCE.md section 1 (scripts/gen_go1_urdf.py).\n'
       '     Leg order FR, FL, RR, RL; joint order hip (x), thigh (y), calf (y). -->\n',
       '<robot name="go1">\n']
out.append('  <link name="trunk">\n' + inertial(5.204, (0.0223, 0.002, -0.0005), 0.01681, 0.06301, 0.07165)
           + '    <collision>\n      <origin xyz="0 0 0" rpy="0 0 0"/>\n'
           '      <geometry><box size="0.3762 0.0935 0.114"/></geometry>\n    </collision>\n  </link>\n')
for leg, sx, sy in LEGS:
    hip_com = (-0.0049 * sx, -0.0076 * sy, -0.0001)   # FR: (-0.0049, +0.0076): y flips for left legs
    thigh_com = (-0.0030, -0.0193 * sy, -0.0305)       # right legs: +0.0193
    out.append(f'  <link name="{leg}_hip">\n' + inertial(0.68, hip_com, 3.34e-4, 6.19e-4, 4.01e-4) + '  </link>\n')
    out.append(f'  <link name="{leg}_thigh">\n' + inertial(1.009, thigh_com, 4.43e-3, 4.49e-3, 7.40e-4)
               + capsule(0.022, 0.15, -0.1065) + '  </link>\n')
    out.append(f'  <link name="{leg}_calf">\n' + inertial(0.196, (0.0043, 0.0010, -0.1462), 1.49e-3, 1.48e-3, 3.6e-5)
               + capsule(0.013, 0.14, -0.09) + '  </link>\n')
    out.append(f'  <link name="{leg}_foot">\n'
               f'    <collision>\n      <origin xyz="0 0 0" rpy="0 0 0"/>\n'
               f'      <geometry><sphere radius="{FOOT_R}"/></geometry>\n    </collision>\n  </link>\n')
    out.append(joint(f"{leg}_hip_joint", "revolute", "trunk", f"{leg}_hip", (HIP_X * sx, HIP_Y * sy, 0), (1, 0, 0), LIMITS["hip"]))
    out.append(joint(f"{leg}_thigh_joint", "revolute", f"{leg}_hip", f"{leg}_thigh", (0, THIGH_Y * sy, 0), (0, 1, 0), LIMITS["thigh"]))
    out.append(joint(f"{leg}_calf_joint", "revolute", f"{leg}_thigh", f"{leg}_calf", (0, 0, -THIGH_L), (0, 1, 0), LIMITS["calf"]))
    out.append(joint(f"{leg}_foot_fixed", "fixed", f"{leg}_calf", f"{leg}_foot", (0, 0, -CALF_L)))
out.append('</robot>\n')
print("".join(out), end="")
