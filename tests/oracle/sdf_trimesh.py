#!/usr/bin/env python3
"""Independent oracle for dip's CPU scene distances: compare with trimesh.

Usage: sdf_trimesh.py MESH POINTS [--signed] [--tol 1e-4]

MESH: an OBJ file, read by trimesh in its own coordinates (dip loads it with Axes::Z_UP, so
both see the same numbers). POINTS: text, one "x y z d" row per query point, where d is
dip's unsigned distance, or with --signed dip's signed distance (negative inside; trimesh's
convention is the opposite, positive inside, so it is negated here). --signed requires a
watertight mesh. Prints a summary line; exits 1 when the max abs difference exceeds --tol
or (signed) a sign disagrees where |d| > tol.
"""
import argparse
import sys

import numpy as np
import trimesh


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("mesh")
    ap.add_argument("points")
    ap.add_argument("--signed", action="store_true")
    ap.add_argument("--tol", type=float, default=1e-4)
    a = ap.parse_args()
    mesh = trimesh.load(a.mesh, force="mesh", process=False)
    data = np.loadtxt(a.points, ndmin=2)
    p, ours = data[:, :3], data[:, 3]
    if a.signed:
        if not mesh.is_watertight:
            print(f"oracle: {a.mesh} is not watertight; signed comparison is meaningless")
            return 1
        theirs = -trimesh.proximity.signed_distance(mesh, p)
    else:
        _, theirs, _ = trimesh.proximity.closest_point(mesh, p)
    err = np.abs(ours - theirs)
    worst = int(np.argmax(err))
    sign_bad = 0
    if a.signed:
        far = np.abs(theirs) > a.tol
        sign_bad = int(np.sum(np.sign(ours[far]) != np.sign(theirs[far])))
    print(
        f"oracle: {len(p)} points, {len(mesh.faces)} faces, max |ours - trimesh| = {err.max():.3e} "
        f"(at {p[worst].tolist()}: ours {ours[worst]:.6f}, trimesh {theirs[worst]:.6f}), "
        f"mean {err.mean():.3e}, sign disagreements {sign_bad}"
    )
    return 0 if err.max() <= a.tol and sign_bad == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
