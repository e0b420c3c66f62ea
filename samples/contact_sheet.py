"""Make the contact sheet the README shows: the bundled arm's ``bend`` clip, six frames.

    python samples/contact_sheet.py          # writes samples/arm2d_bend.png (needs gltfbake[preview])
"""
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

from gltfbake.cli import main  # noqa: E402

OUT = os.path.join(HERE, "arm2d_bend.png")
ARGS = ["preview", os.path.join(HERE, "arm2d.glb"), "-o", OUT, "-a", "bend", "--frames", "6", "--size", "900x330",
        "--fps", "30", "-q"]

if __name__ == "__main__":
    main(ARGS, prog_name="gltfbake")
