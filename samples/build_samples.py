#!/usr/bin/env python3
"""Rebuild the bundled samples (committed, so the README examples run without this step):

    python samples/build_samples.py

arm2d.gltf      the classic 2-D shoulder/elbow/wrist arm (embedded buffer, readable JSON)
arm2d.glb       the same as one binary file
twist_bar.glb   a bar whose tip joint twists to 180 degrees (the candy-wrapper case)
"""
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from gltfbake.samples import arm2d, twist_bar  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))


def main() -> None:
    arm2d().save(os.path.join(HERE, "arm2d.gltf"), embed=True)
    arm2d().save(os.path.join(HERE, "arm2d.glb"))
    twist_bar().save(os.path.join(HERE, "twist_bar.glb"))


if __name__ == "__main__":
    main()
