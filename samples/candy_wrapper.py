#!/usr/bin/env python3
"""The lecture's point in numbers: linear blend skinning against dual quaternions on the bundled
samples (the README's table comes from this script):

    python samples/candy_wrapper.py

twist_bar.glb  the bar's mid cross-section radius (mean distance of its vertices at x = 1 from
               the axis) and the volume of the bar closed by its two end squares, per frame
arm2d.glb      the strip's thickness across the elbow (x = 1) as the elbow bends (clip "bend")
"""
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import gltfbake  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))


def closed_volume(positions, triangles):
    """Volume of the bar with its two open ends capped (trimesh's divergence-theorem volume)."""
    import trimesh

    p = positions
    caps = []
    for end in (0.0, 2.0):
        ring = np.flatnonzero(np.abs(p[:, 0] - end) < 1e-6)
        # the end's four corners (each side strip repeats them), ordered around the axis
        corners = ring[np.unique(np.round(p[ring, 1:], 6), axis=0, return_index=True)[1]]
        angle = np.arctan2(p[corners, 2], p[corners, 1])
        c = corners[np.argsort(angle)]
        fan = [[c[0], c[i], c[i + 1]] for i in range(1, len(c) - 1)]
        caps += fan if end == 2.0 else [f[::-1] for f in fan]
    mesh = trimesh.Trimesh(p, np.vstack([triangles, caps]), process=False)
    return abs(mesh.volume)


def twist_rows(fps=4):
    asset = gltfbake.load(os.path.join(HERE, "twist_bar.glb"))
    rows = []
    lbs = gltfbake.bake(asset, fps=fps).result()
    dqs = gltfbake.bake(asset, fps=fps, skinning="dqs").result()
    key = next(iter(lbs.primitives))
    tri = lbs[key].indices
    rest = None
    for f, t in enumerate(lbs.times):
        out = []
        for res in (lbs, dqs):
            p = res[key].positions[f].astype(np.float64)
            near = np.abs(p[:, 0] - 1.0) < 1e-3
            radius = float(np.sqrt(p[near, 1] ** 2 + p[near, 2] ** 2).mean())
            out += [radius, closed_volume(p, tri)]
        rest = rest or out
        rows.append((t, 180.0 * t, out[0] / rest[0], out[2] / rest[2], out[1] / rest[1], out[3] / rest[3]))
    return rows


def elbow_rows(times=(0.0, 0.4, 0.5, 0.7, 1.0)):
    asset = gltfbake.load(os.path.join(HERE, "arm2d.glb"))
    rest_p = asset.geometry(0, 0).positions
    col = np.flatnonzero(np.abs(rest_p[:, 0] - 1.0) < 1e-6)
    top, bottom = col[np.argmax(rest_p[col, 1])], col[np.argmin(rest_p[col, 1])]
    lbs = gltfbake.bake(asset, animation="bend", times=list(times)).result()
    dqs = gltfbake.bake(asset, animation="bend", times=list(times), skinning="dqs").result()
    key = next(iter(lbs.primitives))
    width = float(rest_p[top, 1] - rest_p[bottom, 1])
    return [(t, *(float(np.linalg.norm(r[key].positions[f, top] - r[key].positions[f, bottom])) / width
                  for r in (lbs, dqs))) for f, t in enumerate(lbs.times)]


def main() -> None:
    print("twist_bar.glb, clip twist: the tip turns about the bar's axis")
    print("| t (s) | twist | mid radius, LBS | mid radius, DQS | volume, LBS | volume, DQS |")
    print("|---|---|---|---|---|---|")
    for t, deg, rl, rd, vl, vd in twist_rows():
        print(f"| {t:.2f} | {deg:.0f} deg | {rl:.1%} | {rd:.1%} | {vl:.1%} | {vd:.1%} |")
    print()
    print("arm2d.glb, clip bend: the strip's thickness across the elbow, as a share of its rest width")
    print("| t (s) | LBS | DQS |")
    print("|---|---|---|")
    for t, lb, dq in elbow_rows():
        print(f"| {t:.2f} | {lb:.1%} | {dq:.1%} |")


if __name__ == "__main__":
    main()
