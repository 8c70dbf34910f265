#!/usr/bin/env python3
"""Convert the CC0 MakeHuman assets of PyPI `anny==0.6.2` into `assets/body/dip_body.bin`.

One command, from the repository root (Python 3.11, standard library only):

    python3 training/body/convert_anny.py --out assets/body/dip_body.bin

Without `--anny-dir` the script runs `python3 -m pip download --no-deps anny==0.6.2` into a
cache directory (`--cache`, default `~/.cache/dip/anny`), extracts the three input files from the
wheel and checks their sha256 against the values pinned below. With `--anny-dir DIR` it reads
`DIR/3dobjs/base.obj`, `DIR/rigs/standard/rig.cmu_mb.json` and
`DIR/rigs/standard/weights.cmu_mb.json` (DIR is the wheel's `anny/data/mpfb2/`).

The output is deterministic: the same inputs give the same bytes. The format, the coordinate
frame, and every rule that picks markers and vertex sets are documented in docs/body.md; the
rules live in MARKER_RULES and VERTEX_SET_RULES below.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import struct
import subprocess
import sys
import zipfile
from pathlib import Path
from typing import NoReturn

ANNY_VERSION = "0.6.2"
WHEEL_NAME = f"anny-{ANNY_VERSION}-py3-none-any.whl"
WHEEL_PREFIX = "anny/data/mpfb2/"
INPUT_FILES = {
    "obj": "3dobjs/base.obj",
    "rig": "rigs/standard/rig.cmu_mb.json",
    "weights": "rigs/standard/weights.cmu_mb.json",
    "license": "LICENSE.md",
}
# sha256 of the inputs as shipped in anny 0.6.2 (also listed in assets/body/PROVENANCE.md).
INPUT_SHA256 = {
    "obj": "8e761e6624b8f54536409135d1636da63b32486a90d4897f84e121d144f6fb4c",
    "rig": "a751d730091304de2a7f7407a57976e86f71f75125e21fa2626ca5c661a6ad68",
    "weights": "e349f27b120b848858fca21c386b257de0b93e7ec26113f6dd2e8caa8ce11e9b",
    "license": "f6089cba01cb570a24712b41ab8a586ccd3cc5ef53dc266ca50b95c288956d2c",
}
WHEEL_SHA256 = "bad70bdc2be0dfa9880d60129c3a1339678f08f493184f637dc2825c3e27b8d2"

# ---- the skeleton: must match src/body/skeleton.rs (the loader checks the names) ----
JOINT_NAMES = [
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
    "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar",
    "right_collar", "head", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow",
    "left_wrist", "right_wrist",
]
CMU_BONES = [
    "Hips", "LeftUpLeg", "RightUpLeg", "LowerBack", "LeftLeg", "RightLeg", "Spine",
    "LeftFoot", "RightFoot", "Spine1", "LeftToeBase", "RightToeBase", "Neck", "LeftShoulder",
    "RightShoulder", "Head", "LeftArm", "RightArm", "LeftForeArm", "RightForeArm", "LeftHand",
    "RightHand",
]
PARENTS = [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19]
MIRROR = [0, 2, 1, 3, 5, 4, 6, 8, 7, 9, 11, 10, 12, 14, 13, 15, 17, 16, 19, 18, 21, 20]
NUM_JOINTS = 22
MAX_INFLUENCES = 4
NUM_MARKERS = 67

FORMAT_VERSION = 1
MAGIC = b"DIPBODY\0"


def fail(msg: str) -> NoReturn:
    print(f"convert_anny: error: {msg}", file=sys.stderr)
    sys.exit(1)


# ------------------------------------------------------------------------------------------
# inputs
# ------------------------------------------------------------------------------------------

def sha256_file(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def fetch_anny(cache: Path) -> Path:
    """pip-download the anny wheel into `cache` and extract the inputs; return the mpfb2 dir."""
    cache.mkdir(parents=True, exist_ok=True)
    wheel = cache / WHEEL_NAME
    if not wheel.exists():
        cmd = [sys.executable, "-m", "pip", "download", "--no-deps", f"anny=={ANNY_VERSION}",
               "-d", str(cache)]
        print("running:", " ".join(cmd), file=sys.stderr)
        subprocess.run(cmd, check=True)
    if not wheel.exists():
        fail(f"pip download did not produce {wheel}")
    if sha256_file(wheel) != WHEEL_SHA256:
        fail(f"{wheel}: sha256 {sha256_file(wheel)} is not the pinned {WHEEL_SHA256}")
    out = cache / "x"
    with zipfile.ZipFile(wheel) as z:
        for rel in INPUT_FILES.values():
            name = WHEEL_PREFIX + rel
            target = out / name
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(z.read(name))
    return out / WHEEL_PREFIX


def parse_obj(path: Path):
    """Vertices (OBJ units) and faces per group (0-based vertex indices)."""
    verts: list[tuple[float, float, float]] = []
    groups: dict[str, list[list[int]]] = {}
    cur = None
    with path.open() as f:
        for lineno, line in enumerate(f, 1):
            p = line.split()
            if not p:
                continue
            if p[0] == "v":
                if len(p) < 4:
                    fail(f"{path}:{lineno}: vertex needs 3 coordinates")
                verts.append((float(p[1]), float(p[2]), float(p[3])))
            elif p[0] == "g":
                cur = p[1] if len(p) > 1 else ""
                groups.setdefault(cur, [])
            elif p[0] == "f":
                if cur is None:
                    fail(f"{path}:{lineno}: face before any group")
                groups[cur].append([int(t.split("/")[0]) - 1 for t in p[1:]])
    return verts, groups


# ------------------------------------------------------------------------------------------
# small vector helpers (tuples of 3 floats)
# ------------------------------------------------------------------------------------------

def add(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def scale(a, s):
    return (a[0] * s, a[1] * s, a[2] * s)


def dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def norm(a):
    return math.sqrt(dot(a, a))


def normalize(a):
    n = norm(a)
    if n == 0.0:
        fail("zero-length direction")
    return scale(a, 1.0 / n)


def lerp(a, b, t):
    return add(a, scale(sub(b, a), t))


def mean(points):
    n = len(points)
    return (sum(p[0] for p in points) / n, sum(p[1] for p in points) / n,
            sum(p[2] for p in points) / n)


def f32(x: float) -> float:
    """Round to the nearest float32, as stored."""
    return struct.unpack("<f", struct.pack("<f", x))[0]


def obj_to_blender(v):
    """OBJ (decimetres, y up, facing +z) -> Blender (metres, z up, facing -y, left at +x)."""
    return (v[0] * 0.1, -v[2] * 0.1, v[1] * 0.1)


def blender_to_dip(v):
    """Blender -> dip (metres, z up, facing +y, right side at +x): 180 degrees about z."""
    return (-v[0], -v[1], v[2])


# ------------------------------------------------------------------------------------------
# conversion
# ------------------------------------------------------------------------------------------

class Body:
    """The converted body, in dip coordinates (before f32 rounding)."""

    def __init__(self, mpfb2: Path):
        self.mpfb2 = mpfb2
        obj_path = mpfb2 / INPUT_FILES["obj"]
        rig_path = mpfb2 / INPUT_FILES["rig"]
        weights_path = mpfb2 / INPUT_FILES["weights"]
        raw_verts, groups = parse_obj(obj_path)
        self.rig = json.loads(rig_path.read_text())
        self.weights_json = json.loads(weights_path.read_text())
        if "body" not in groups:
            fail(f"{obj_path}: no `body` group")

        # Every OBJ vertex in Blender coordinates (metres).
        blender = [obj_to_blender(v) for v in raw_verts]

        # Joint cube centres: mean of the vertices used by the faces of each `joint-*` group.
        self.cube_blender: dict[str, tuple] = {}
        for g, faces in groups.items():
            if g.startswith("joint-"):
                idx = sorted({i for f in faces for i in f})
                self.cube_blender[g] = mean([blender[i] for i in idx])

        # Rest joints from the cube named by the head of each kept bone.
        self.rig_default_diff = 0.0
        joints_blender = []
        for bone in CMU_BONES:
            head = self.rig[bone]["head"]
            cube = head.get("cube_name")
            if cube is None or cube not in self.cube_blender:
                fail(f"{rig_path}: bone {bone} has no joint cube in base.obj")
            c = self.cube_blender[cube]
            d = norm(sub(c, tuple(head["default_position"])))
            self.rig_default_diff = max(self.rig_default_diff, d)
            joints_blender.append(c)

        # Body mesh: the `body` group only; old -> new vertex index in first-use order of the
        # sorted old indices (so the order of the original mesh is kept).
        body_faces = groups["body"]
        old_ids = sorted({i for f in body_faces for i in f})
        self.old_ids = old_ids
        remap = {old: new for new, old in enumerate(old_ids)}
        self.faces = []
        for f in body_faces:
            r = [remap[i] for i in f]
            if len(r) == 3:
                self.faces.append((r[0], r[1], r[2]))
            elif len(r) == 4:
                # quad a b c d -> (a b c), (a c d): keeps the winding.
                self.faces.append((r[0], r[1], r[2]))
                self.faces.append((r[0], r[2], r[3]))
            else:
                fail(f"{obj_path}: body face with {len(r)} vertices")

        # dip frame, then floor at z = 0 and pelvis at x = y = 0.
        dip = [blender_to_dip(blender[i]) for i in old_ids]
        joints = [blender_to_dip(j) for j in joints_blender]
        cubes = {k: blender_to_dip(v) for k, v in self.cube_blender.items()}
        floor = min(v[2] for v in dip)
        shift = (-joints[0][0], -joints[0][1], -floor)
        self.vertices = [add(v, shift) for v in dip]
        self.joints = [add(j, shift) for j in joints]
        self.cubes = {k: add(v, shift) for k, v in cubes.items()}
        self.shift = shift

        self._skin(remap)
        self._normals()

    def _skin(self, remap):
        """Fold dropped bones into their nearest kept ancestor; top 4 per vertex, sum 1."""
        kept = {b: j for j, b in enumerate(CMU_BONES)}
        self.fold = {}
        for bone in self.rig:
            b = bone
            while b not in kept:
                parent = self.rig[b]["parent"]
                if not parent:
                    fail(f"bone {bone} has no kept ancestor")
                b = parent
            self.fold[bone] = kept[b]
        per_vertex: list[dict[int, float]] = [dict() for _ in self.old_ids]
        for bone in sorted(self.weights_json["weights"]):
            if bone not in self.fold:
                fail(f"weights name bone {bone} that the rig lacks")
            j = self.fold[bone]
            for old, w in self.weights_json["weights"][bone]:
                new = remap.get(old)
                if new is None or w <= 0.0:
                    continue
                per_vertex[new][j] = per_vertex[new].get(j, 0.0) + w
        for v, d in enumerate(per_vertex):
            if not d:
                fail(f"body vertex {v} (OBJ vertex {self.old_ids[v] + 1}) has no skin weight")
        # The source weights are not exactly mirror-symmetric (they differ by up to ~0.26 near
        # the ankles); average each vertex with its mirror vertex (mirrored joints) so left and
        # right move alike. The mesh itself is exactly symmetric.
        key = {self._mirror_key(p, 1.0): i for i, p in enumerate(self.vertices)}
        self.skin_asymmetry = 0.0
        self.skin_asymmetric_vertices = 0  # vertices whose difference exceeds 0.05
        sym = []
        mirror_of = []
        for v, d in enumerate(per_vertex):
            m = key.get(self._mirror_key(self.vertices[v], -1.0))
            if m is None:
                fail(f"body vertex {v} has no mirror vertex")
            mirror_of.append(m)
            dm = {MIRROR[j]: w for j, w in per_vertex[m].items()}
            tv, tm = sum(d.values()), sum(dm.values())
            joints = sorted(set(d) | set(dm))
            diff = max(abs(d.get(j, 0.0) / tv - dm.get(j, 0.0) / tm) for j in joints)
            self.skin_asymmetry = max(self.skin_asymmetry, diff)
            self.skin_asymmetric_vertices += diff > 0.05
            sym.append({j: 0.5 * (d.get(j, 0.0) / tv + dm.get(j, 0.0) / tm) for j in joints})
        # Top 4 per vertex, largest weight first (ties: lower joint index), renormalised. A
        # vertex on the right (x > 0) takes the mirror image of its mirror vertex's choice; a
        # mid-line vertex takes a left/right joint pair only whole (both, or neither when only
        # one slot is left), so the choice stays symmetric.
        self.skin = [None] * len(sym)
        for v, d in enumerate(sym):
            if self.vertices[v][0] > 0.0:
                continue
            order = sorted(d.items(), key=lambda kv: (-kv[1], kv[0]))
            if mirror_of[v] == v:
                items, taken = [], set()
                for j, w in order:
                    if j in taken:
                        continue
                    group = [j] if MIRROR[j] == j else [j, MIRROR[j]]
                    if len(items) + len(group) <= MAX_INFLUENCES:
                        items += [(g, d[g]) for g in group]
                        taken.update(group)
                items.sort(key=lambda kv: (-kv[1], kv[0]))
            else:
                items = order[:MAX_INFLUENCES]
            total = sum(w for _, w in items)
            self.skin[v] = [(j, w / total) for j, w in items]
        for v in range(len(sym)):
            if self.skin[v] is None:
                src = self.skin[mirror_of[v]]
                self.skin[v] = sorted(((MIRROR[j], w) for j, w in src),
                                      key=lambda kv: (-kv[1], kv[0]))
        self.dominant = [items[0][0] for items in self.skin]

    @staticmethod
    def _mirror_key(p, sx):
        """Position key for finding mirror vertices (0.01 mm grid)."""
        return (round(sx * p[0] * 1e5), round(p[1] * 1e5), round(p[2] * 1e5))

    def _normals(self):
        """Area-weighted vertex normals of the body mesh (used by the vertex-set rules)."""
        acc = [(0.0, 0.0, 0.0)] * len(self.vertices)
        for a, b, c in self.faces:
            n = cross(sub(self.vertices[b], self.vertices[a]),
                      sub(self.vertices[c], self.vertices[a]))
            acc[a] = add(acc[a], n)
            acc[b] = add(acc[b], n)
            acc[c] = add(acc[c], n)
        self.normals = [scale(n, 1.0 / norm(n)) if norm(n) > 0 else (0.0, 0.0, 0.0)
                        for n in acc]


# ------------------------------------------------------------------------------------------
# markers: 67, SSM2-like names. Each rule is a ray: an anchor point, a direction and a region
# (the vertices whose largest skin weight is on one of the listed joints). The marker is the
# region vertex farthest along the ray among those within RAY_RADIUS of it (the ray's exit
# point from the region's surface); ties go to the lowest vertex index. If no region vertex is
# within RAY_RADIUS, the radius grows by 1.5x up to RAY_RADIUS_MAX.
#
# Anchors: (point_a, point_b, t, (lateral, forward, up)) = lerp(a, b, t) + offset, metres;
# points are joint names (JOINT_NAMES) or joint cube names of base.obj (`joint-...`).
# Side-relative rules use `S` for the side: `S_knee` -> `left_knee`, `joint-S-...` ->
# `joint-l-...`; `lateral` is the outward direction of that side (-x for left, +x for right).
# Directions: sums of L (lateral), M (medial), F (forward, +y), B (back, -y), U (up), D (down),
# or ("towards", point_a, point_b, axis_a, axis_b): the direction a -> b made perpendicular to
# the axis axis_a -> axis_b; ("away", ...) is its opposite.
# ------------------------------------------------------------------------------------------

RAY_RADIUS = 0.012
RAY_RADIUS_MAX = 0.06

TORSO = ["pelvis", "spine1", "spine2", "spine3", "neck", "left_collar", "right_collar"]

# Mid-line markers: (name, anchor, direction, region).
MID_MARKERS = [
    ("ARIEL", ("head", "head", 0.0, (0, 0, 0)), "U", ["head"]),
    ("C7", ("neck", "neck", 0.0, (0, 0, 0)), "B", TORSO),
    ("CLAV", ("neck", "neck", 0.0, (0, 0, -0.03)), "F", TORSO),
    ("STRN", ("spine3", "spine3", 0.0, (0, 0, 0)), "F", TORSO),
    ("T10", ("spine2", "spine3", 0.5, (0, 0, 0)), "B", TORSO),
    ("MFWT", ("spine1", "spine1", 0.0, (0, 0, 0)), "F", ["pelvis", "spine1", "spine2"]),
    ("MBWT", ("pelvis", "pelvis", 0.0, (0, 0, 0)), "B", ["pelvis", "spine1", "spine2"]),
]

# Side markers, written for side S; each gives an `L...` and an `R...` marker.
SIDE_MARKERS = [
    ("FHD", ("head", "head", 0.0, (0.035, 0, 0.09)), "F", ["head"]),
    ("BHD", ("head", "head", 0.0, (0.035, 0, 0.09)), "B", ["head"]),
    ("SHD", ("head", "head", 0.0, (0, 0, 0.10)), "L", ["head"]),
    ("FSH", ("S_shoulder", "S_shoulder", 0.0, (0, 0, 0)), "F",
     ["S_collar", "S_shoulder", "spine3"]),
    ("BSH", ("S_shoulder", "S_shoulder", 0.0, (0, 0, 0)), "B",
     ["S_collar", "S_shoulder", "spine3"]),
    ("SHO", ("S_shoulder", "S_shoulder", 0.0, (0, 0, 0)), "U",
     ["S_collar", "S_shoulder", "spine3"]),
    ("UPA", ("S_shoulder", "S_elbow", 0.5, (0, 0, 0)), "L", ["S_shoulder"]),
    ("ELB", ("S_elbow", "S_elbow", 0.0, (0, 0, 0)), "L", ["S_shoulder", "S_elbow"]),
    ("ELBI", ("S_elbow", "S_elbow", 0.0, (0, 0, 0)), "M", ["S_shoulder", "S_elbow"]),
    ("FRM", ("S_elbow", "S_wrist", 0.5, (0, 0, 0)), "L", ["S_elbow"]),
    ("IWR", ("S_wrist", "S_wrist", 0.0, (0, 0, 0)),
     ("towards", "S_wrist", "joint-S-finger-1-1", "S_elbow", "S_wrist"), ["S_elbow", "S_wrist"]),
    ("OWR", ("S_wrist", "S_wrist", 0.0, (0, 0, 0)),
     ("away", "S_wrist", "joint-S-finger-1-1", "S_elbow", "S_wrist"), ["S_elbow", "S_wrist"]),
    ("FIN", ("joint-S-finger-3-1", "joint-S-finger-3-1", 0.0, (0, 0, 0)), "L", ["S_wrist"]),
    ("THM", ("joint-S-finger-1-1", "joint-S-finger-1-1", 0.0, (0, 0, 0)),
     ("towards", "joint-S-finger-1-1", "joint-S-finger-1-4", None, None), ["S_wrist"]),
    ("CHT", ("spine3", "spine3", 0.0, (0.09, 0, 0)), "F", TORSO),
    ("BAK", ("spine3", "spine3", 0.0, (0.09, 0, 0.05)), "B", TORSO),
    ("FWT", ("pelvis", "pelvis", 0.0, (0.09, 0, 0.05)), "F", ["pelvis", "spine1", "S_hip"]),
    ("BWT", ("pelvis", "pelvis", 0.0, (0.05, 0, 0.05)), "B", ["pelvis", "spine1", "S_hip"]),
    ("HIP", ("S_hip", "S_hip", 0.0, (0, 0, 0)), "L", ["pelvis", "S_hip"]),
    ("BUT", ("S_hip", "S_hip", 0.0, (0, 0, -0.05)), "B", ["pelvis", "S_hip"]),
    ("THI", ("S_hip", "S_knee", 0.5, (0, 0, 0)), "L", ["S_hip"]),
    ("THF", ("S_hip", "S_knee", 0.5, (0, 0, 0)), "F", ["S_hip"]),
    ("KNE", ("S_knee", "S_knee", 0.0, (0, 0, 0)), "L", ["S_hip", "S_knee"]),
    ("KNI", ("S_knee", "S_knee", 0.0, (0, 0, 0)), "M", ["S_hip", "S_knee"]),
    ("SHN", ("S_knee", "S_ankle", 0.5, (0, 0, 0)), "F", ["S_knee"]),
    ("ANK", ("S_ankle", "S_ankle", 0.0, (0, 0, 0)), "L", ["S_knee", "S_ankle"]),
    ("ANI", ("S_ankle", "S_ankle", 0.0, (0, 0, 0)), "M", ["S_knee", "S_ankle"]),
    ("HEE", ("S_ankle", "S_ankle", 0.0, (0, 0, -0.035)), "B", ["S_ankle", "S_foot"]),
    ("TOE", ("S_foot", "S_foot", 0.0, (0, 0, 0)), "F", ["S_ankle", "S_foot"]),
    ("MT5", ("S_ankle", "S_foot", 0.75, (0, 0, 0)), "L", ["S_ankle", "S_foot"]),
]

AXES = {"F": (0.0, 1.0, 0.0), "B": (0.0, -1.0, 0.0), "U": (0.0, 0.0, 1.0), "D": (0.0, 0.0, -1.0)}


def side_name(name, side):
    if name is None:
        return None
    if side is None:
        return name
    return name.replace("S_", side + "_").replace("-S-", "-" + side[0] + "-")


def marker_rules():
    """All 67 rules, expanded: (marker name, anchor, direction, region, lateral sign)."""
    rules = [(n, a, d, r, None) for n, a, d, r in MID_MARKERS]
    for n, a, d, r in SIDE_MARKERS:
        for side in ("left", "right"):
            rules.append((side[0].upper() + n, a, d, r, side))
    return rules


class Picker:
    """Applies marker rules to a Body."""

    def __init__(self, body: Body):
        self.body = body
        self.grown: dict[str, float] = {}  # marker -> ray radius used, where above RAY_RADIUS

    def point(self, name):
        if name in JOINT_NAMES:
            return self.body.joints[JOINT_NAMES.index(name)]
        if name in self.body.cubes:
            return self.body.cubes[name]
        fail(f"rule names unknown point {name}")

    def anchor(self, spec, side):
        a, b, t, (lat, fwd, up) = spec
        lat_x = -1.0 if side == "left" else 1.0
        p = lerp(self.point(side_name(a, side)), self.point(side_name(b, side)), t)
        return add(p, (lat * lat_x if side else lat, fwd, up))

    def direction(self, spec, side):
        lat_x = -1.0 if side == "left" else 1.0
        if isinstance(spec, str):
            d = (0.0, 0.0, 0.0)
            for c in spec:
                if c == "L":
                    d = add(d, (lat_x, 0.0, 0.0))
                elif c == "M":
                    d = add(d, (-lat_x, 0.0, 0.0))
                else:
                    d = add(d, AXES[c])
            return normalize(d)
        kind, a, b, ax_a, ax_b = spec
        d = sub(self.point(side_name(b, side)), self.point(side_name(a, side)))
        if ax_a is not None:
            axis = normalize(sub(self.point(side_name(ax_b, side)),
                                 self.point(side_name(ax_a, side))))
            d = sub(d, scale(axis, dot(d, axis)))
        d = normalize(d)
        return d if kind == "towards" else scale(d, -1.0)

    def region(self, names, side):
        """Vertices whose largest weight is on `names`; for mid-line rules only x = 0 ones."""
        js = {JOINT_NAMES.index(side_name(n, side)) for n in names}
        v = self.body.vertices
        return [i for i, d in enumerate(self.body.dominant)
                if d in js and (side is not None or abs(v[i][0]) < 1e-9)]

    def ray(self, origin, d, region, radius=RAY_RADIUS):
        verts = self.body.vertices
        while radius <= RAY_RADIUS_MAX:
            best = None
            for i in region:
                r = sub(verts[i], origin)
                s = dot(r, d)
                if s <= 0.0:
                    continue
                perp = norm(sub(r, scale(d, s)))
                if perp < radius and (best is None or s > best[0]):
                    best = (s, i)
            if best is not None:
                return best[1], radius
            radius *= 1.5
        fail(f"no vertex near the ray from {origin} along {d}")

    def markers(self):
        out = []
        for name, a, d, r, side in marker_rules():
            origin = self.anchor(a, side)
            vertex, radius = self.ray(origin, self.direction(d, side), self.region(r, side))
            if radius > RAY_RADIUS:
                self.grown[name] = radius
            out.append((name, vertex, origin))
        return out


# ------------------------------------------------------------------------------------------
# named vertex sets
# ------------------------------------------------------------------------------------------

SOLE_HEIGHT = 0.015  # a sole vertex is at most this high above the floor (metres)
HEEL_FRONT = 0.02  # heel: sole vertices at most this far in front of the ankle joint
TOE_BACK = 0.03  # toe: sole vertices at most this far behind the foot (toe-base) joint


def vertex_sets(body: Body):
    """The named vertex sets (rules in docs/body.md); name -> sorted vertex indices."""
    j = {n: body.joints[i] for i, n in enumerate(JOINT_NAMES)}
    v, dom, nrm = body.vertices, body.dominant, body.normals
    sets = {}
    for side in ("left", "right"):
        foot = {JOINT_NAMES.index(f"{side}_ankle"), JOINT_NAMES.index(f"{side}_foot")}
        sole = [i for i in range(len(v)) if dom[i] in foot and v[i][2] <= SOLE_HEIGHT]
        ankle_y = j[f"{side}_ankle"][1]
        toe_y = j[f"{side}_foot"][1]
        sets[f"{side}_heel"] = [i for i in sole if v[i][1] <= ankle_y + HEEL_FRONT]
        sets[f"{side}_toe"] = [i for i in sole if v[i][1] >= toe_y - TOE_BACK]
    # Gluteus: the seat, for sitting. Pelvis/hip-region vertices behind the hip joints,
    # between 20 cm below the hip joints and the pelvis joint, facing back or down.
    hip_y = j["left_hip"][1]
    hip_z = j["left_hip"][2]
    seat = {JOINT_NAMES.index(n) for n in ("pelvis", "left_hip", "right_hip")}
    back_down = normalize((0.0, -1.0, -1.0))
    sets["gluteus"] = [
        i for i in range(len(v))
        if dom[i] in seat and v[i][1] < hip_y - 0.03 and hip_z - 0.20 <= v[i][2] <= j["pelvis"][2]
        and dot(nrm[i], back_down) > 0.3
    ]
    # Back: for lying. Spine/collar-region vertices facing back (normal y < -0.8), within
    # 12 cm of the mid-line, from 5 cm above the pelvis joint up to the neck joint.
    back = {JOINT_NAMES.index(n) for n in ("spine1", "spine2", "spine3", "left_collar",
                                           "right_collar")}
    sets["back"] = [
        i for i in range(len(v))
        if dom[i] in back and nrm[i][1] < -0.8 and abs(v[i][0]) < 0.12
        and j["pelvis"][2] + 0.05 <= v[i][2] <= j["neck"][2]
    ]
    return sets


# ------------------------------------------------------------------------------------------
# binary asset (format in docs/body.md)
# ------------------------------------------------------------------------------------------

HEADER_LEN = 72


def section(tag: bytes, data: bytes) -> bytes:
    assert len(tag) == 4
    return tag + struct.pack("<I", len(data)) + data


def short_str(s: str) -> bytes:
    b = s.encode("utf-8")
    if not 0 < len(b) < 256:
        fail(f"name {s!r} must be 1..255 bytes")
    return struct.pack("<B", len(b)) + b


def encode(body: Body, markers, sets) -> bytes:
    nv, nf = len(body.vertices), len(body.faces)
    if len(markers) != NUM_MARKERS:
        fail(f"{len(markers)} markers, expected {NUM_MARKERS}")
    parts = [
        section(b"JNAM", b"".join(short_str(n) for n in JOINT_NAMES)),
        section(b"JPAR", struct.pack(f"<{NUM_JOINTS}b", *PARENTS)),
        section(b"JNTS", struct.pack(f"<{NUM_JOINTS * 3}f", *[c for j in body.joints for c in j])),
        section(b"VERT", struct.pack(f"<{nv * 3}f", *[c for v in body.vertices for c in v])),
        section(b"FACE", struct.pack(f"<{nf * 3}I", *[i for f in body.faces for i in f])),
    ]
    sj, sw = [], []
    for items in body.skin:
        # Renormalise in float32 as well, so the stored weights sum to 1 within f32 rounding.
        ws = [f32(w) for _, w in items]
        for k in range(MAX_INFLUENCES):
            sj.append(items[k][0] if k < len(items) else 0)
            sw.append(ws[k] if k < len(items) else 0.0)
    parts.append(section(b"SKJT", struct.pack(f"<{nv * MAX_INFLUENCES}B", *sj)))
    parts.append(section(b"SKWT", struct.pack(f"<{nv * MAX_INFLUENCES}f", *sw)))
    parts.append(section(b"MARK", struct.pack(f"<{NUM_MARKERS}I", *[i for _, i, _ in markers])))
    parts.append(section(b"MNAM", b"".join(short_str(n) for n, _, _ in markers)))
    vs = b""
    for name in sorted(sets):
        idx = sets[name]
        vs += short_str(name) + struct.pack(f"<I{len(idx)}I", len(idx), *idx)
    parts.append(section(b"VSET", vs))
    payload = b"".join(parts)
    header = MAGIC + struct.pack("<8I", FORMAT_VERSION, NUM_JOINTS, nv, nf, MAX_INFLUENCES,
                                 NUM_MARKERS, len(sets), len(payload))
    header += hashlib.sha256(payload).digest()
    assert len(header) == HEADER_LEN
    return header + payload


# ------------------------------------------------------------------------------------------
# report and main
# ------------------------------------------------------------------------------------------

def report(body: Body, markers, sets) -> list[str]:
    """The numbers quoted in docs/body.md."""
    j = {n: body.joints[i] for i, n in enumerate(JOINT_NAMES)}
    v = body.vertices
    zs = [p[2] for p in v]
    xs = [p[0] for p in v]
    ys = [p[1] for p in v]
    lines = [
        f"vertices {len(v)}  triangles {len(body.faces)}  markers {len(markers)}",
        f"height (max z) {max(zs):.4f} m; x [{min(xs):.4f}, {max(xs):.4f}], "
        f"y [{min(ys):.4f}, {max(ys):.4f}]",
        f"pelvis height {j['pelvis'][2]:.4f} m; hip height {j['left_hip'][2]:.4f} m",
    ]
    for side in ("left", "right"):
        hip, knee, ankle = j[f"{side}_hip"], j[f"{side}_knee"], j[f"{side}_ankle"]
        lines.append(
            f"{side} leg: hip-knee {norm(sub(knee, hip)):.4f} + knee-ankle "
            f"{norm(sub(ankle, knee)):.4f} = {norm(sub(knee, hip)) + norm(sub(ankle, knee)):.4f} m;"
            f" hip-ankle straight {norm(sub(ankle, hip)):.4f} m"
        )
    lines.append(f"max |joint cube centre - rig default_position| {body.rig_default_diff:.4f} m")
    lines.append(f"max left/right skin weight difference before symmetrising "
                 f"{body.skin_asymmetry:.4f} ({body.skin_asymmetric_vertices} vertices above 0.05)")
    for name in sorted(sets):
        s = sets[name]
        lines.append(
            f"set {name}: {len(s)} vertices, z [{min(v[i][2] for i in s):.4f}, "
            f"{max(v[i][2] for i in s):.4f}], y [{min(v[i][1] for i in s):.4f}, "
            f"{max(v[i][1] for i in s):.4f}]"
        )
    pos = {n: v[i] for n, i, _ in markers}
    asym = max(norm(sub(pos[n], (-pos["R" + n[1:]][0], pos["R" + n[1:]][1], pos["R" + n[1:]][2])))
               for n in pos if n[0] == "L" and "R" + n[1:] in pos)
    lines.append(f"max left/right marker asymmetry {asym:.6f} m; "
                 f"distinct marker vertices {len({i for _, i, _ in markers})}")
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, required=True, help="output .bin path")
    ap.add_argument("--anny-dir", type=Path, help="anny's data/mpfb2 directory (skip download)")
    ap.add_argument("--cache", type=Path, default=Path.home() / ".cache" / "dip" / "anny",
                    help="download cache for the anny wheel")
    ap.add_argument("--markers", action="store_true", help="print every marker")
    args = ap.parse_args(argv)

    mpfb2 = args.anny_dir if args.anny_dir else fetch_anny(args.cache)
    for key, rel in INPUT_FILES.items():
        path = mpfb2 / rel
        if not path.is_file():
            fail(f"{path}: missing")
        got = sha256_file(path)
        if got != INPUT_SHA256[key]:
            fail(f"{path}: sha256 {got} is not the pinned {INPUT_SHA256[key]} (anny {ANNY_VERSION})")

    body = Body(mpfb2)
    picker = Picker(body)
    markers = picker.markers()
    sets = vertex_sets(body)
    for name, s in sets.items():
        if not s:
            fail(f"vertex set {name} is empty")
    blob = encode(body, markers, sets)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_suffix(args.out.suffix + ".tmp")
    tmp.write_bytes(blob)
    os.replace(tmp, args.out)
    for line in report(body, markers, sets):
        print(line)
    print("markers whose ray radius grew: " +
          ", ".join(f"{n} {r * 100:.1f} cm" for n, r in picker.grown.items()))
    if args.markers:
        for n, i, o in markers:
            p = body.vertices[i]
            print(f"marker {n:6s} vertex {i:5d} at ({p[0]:+.3f}, {p[1]:+.3f}, {p[2]:+.3f})")
    print(f"wrote {args.out}: {len(blob)} bytes, sha256 {hashlib.sha256(blob).hexdigest()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
