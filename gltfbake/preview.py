"""Pictures of a bake: contact sheets, animated GIFs and error maps, drawn on the CPU by
:mod:`gltfbake.raster` and laid out, labelled and encoded with Pillow (the ``[preview]`` extra:
it writes PNG and GIF and has a font; matplotlib would cost seconds to import and draw a
100,000-triangle frame much slower than a depth buffer does).

Every frame of a picture uses one camera, framing the bounding box of the whole bake (all
frames, all primitives), so motion shows as motion.
"""
from __future__ import annotations

import numpy as np

from .errors import UsageError, warn
from .raster import VIEWS, Camera, rasterize, shade

BACKGROUND = (255, 255, 255)
MESH = np.array([178.0, 190.0, 214.0])
LABEL = 16  # pixels of each cell's label strip
SHEET_SIZE = (1024, 768)
SHEET_FRAMES = 12
MAX_GIF_FRAMES = 3000  # a GIF of every baked frame: more than this is a request for a film


def _pil():
    try:
        from PIL import Image, ImageDraw, ImageFont
    except ImportError:
        raise UsageError('pictures need Pillow: pip install "gltfbake[preview]"') from None
    return Image, ImageDraw, ImageFont


def parse_size(text: str) -> tuple[int, int]:
    w, sep, h = text.lower().partition("x")
    if not (sep and w.isdigit() and h.isdigit() and 16 <= int(w) <= 8192 and 16 <= int(h) <= 8192):
        raise UsageError(f"--size {text!r}: give WxH in pixels, each 16 to 8192 (e.g. 1024x768)")
    return int(w), int(h)


class Frames:
    """What a picture draws: times [F], and per primitive positions [F, V, 3] and triangles [T, 3]."""

    def __init__(self, times, positions: dict, triangles: dict):
        self.times = np.asarray(times, np.float64)
        self.positions, self.triangles = positions, triangles
        if not positions:
            raise UsageError("nothing to draw: the bake has no primitives")

    def bounds(self) -> np.ndarray:
        """[2, 3]: min and max over every frame and primitive."""
        lo = np.min([p.reshape(-1, 3).min(0) for p in self.positions.values()], axis=0)
        hi = np.max([p.reshape(-1, 3).max(0) for p in self.positions.values()], axis=0)
        return np.array([lo, hi], np.float64)

    @classmethod
    def from_npz(cls, path, loaded=None):
        """The frames of an NPZ bake; ``loaded``: its (times, {key: positions}) when the caller
        has read them already (only the triangles are read then)."""
        from .compare import load_npz

        times, prims = load_npz(path) if loaded is None else loaded
        tris = {}
        with np.load(path, allow_pickle=False) as d:
            for key in prims:
                if f"{key}/indices" not in d.files:
                    raise UsageError(f"{path}: {key} has no indices member: cannot draw it")
                tris[key] = np.asarray(d[f"{key}/indices"], np.int64)
                if tris[key].size and (tris[key].min() < 0 or tris[key].max() >= prims[key].shape[1]):
                    raise UsageError(f"{path}: {key}/indices name vertices it does not have")
        return cls(times, prims, tris)

    @classmethod
    def from_bake(cls, result):
        return cls(result.times, {k: p.positions for k, p in result.primitives.items()},
                   {k: np.asarray(p.indices, np.int64) for k, p in result.primitives.items()})


def render(frames: Frames, f: int, camera: Camera, colours: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(image [h, w, 3] uint8, coverage [h, w] bool) of frame ``f``: every primitive together,
    flat-shaded (``colours``: {key: [V, 3]} colours per vertex, interpolated, unshaded)."""
    pts, tris, cols = [], [], []
    offset = 0
    for key, pos in frames.positions.items():
        t = frames.triangles[key]
        p = pos[f].astype(np.float64)
        if colours is None:
            cols.append(shade(p, t, camera)[:, None] * MESH)
        else:  # data, drawn unshaded: per vertex [V, 3], interpolated across each triangle
            cols.append(colours[key][t])
        pts.append(p)
        tris.append(t + offset)
        offset += len(p)
    points = np.concatenate(pts)
    image, owner = rasterize(camera.project(points), np.concatenate(tris), np.concatenate(cols),
                             camera.width, camera.height, BACKGROUND)
    return image, owner >= 0


def pick(count: int, frames: int) -> np.ndarray:
    """``count`` frame indices evenly spaced over ``frames`` (all of them when there are fewer)."""
    return np.unique(np.round(np.linspace(0, frames - 1, min(count, frames))).astype(np.int64))


def grid(n: int, width: int, height: int) -> tuple[int, int]:
    """(columns, rows) for ``n`` cells in ``width`` x ``height``: cells as close to square as fit."""
    best = (n, 1)
    best_side = 0.0
    for cols in range(1, n + 1):
        rows = -(-n // cols)
        side = min(width / cols, (height / rows) - LABEL)
        if side > best_side:
            best, best_side = (cols, rows), side
    return best


def contact_sheet(frames: Frames, count: int = SHEET_FRAMES, size=SHEET_SIZE, view: str = "front"):
    """A Pillow image of ``count`` evenly spaced frames in a grid, each labelled with its time;
    returns (image, [(frame index, (x0, y0, x1, y1) of its drawing area)])."""
    image_mod, draw_mod, font_mod = _pil()
    width, height = size
    chosen = pick(count, len(frames.times))
    cols, rows = grid(len(chosen), width, height)
    cw, ch = width // cols, height // rows
    if cw < 8 or ch - LABEL < 8:
        raise UsageError(f"--size {width}x{height} is too small for {len(chosen)} frames")
    sheet = image_mod.new("RGB", (width, height), BACKGROUND)
    draw = draw_mod.Draw(sheet)
    font = font_mod.load_default(size=12)
    bounds = frames.bounds()
    camera = Camera(bounds, cw, ch - LABEL, view)
    cells, covered = [], False
    for n, f in enumerate(chosen):
        x, y = (n % cols) * cw, (n // cols) * ch
        pic, cover = render(frames, int(f), camera)
        covered = covered or bool(cover.any())
        sheet.paste(image_mod.fromarray(pic), (x, y + LABEL))
        draw.text((x + 3, y + 1), f"t = {frames.times[f]:.3f} s", fill=(40, 40, 40), font=font)
        cells.append((int(f), (x, y + LABEL, x + cw, y + ch)))
    _warn_if_empty(covered, bounds, view)
    return sheet, cells, camera


def gif_frames(frames: Frames, size=(512, 512), view: str = "front") -> list:
    """Pillow images, one per baked time, each labelled with its time (so no two are the same
    picture: GIF writers merge identical consecutive frames)."""
    image_mod, draw_mod, font_mod = _pil()
    width, height = size
    camera = Camera(frames.bounds(), width, height - LABEL, view)
    font = font_mod.load_default(size=12)
    out, covered = [], False
    for f in range(len(frames.times)):
        pic, cover = render(frames, f, camera)
        covered = covered or bool(cover.any())
        im = image_mod.new("RGB", (width, height), BACKGROUND)
        im.paste(image_mod.fromarray(pic), (0, LABEL))
        draw_mod.Draw(im).text((3, 1), f"t = {frames.times[f]:.3f} s  ({f + 1}/{len(frames.times)})",
                               fill=(40, 40, 40), font=font)
        out.append(im)
    _warn_if_empty(covered, frames.bounds(), view)
    return out


def _warn_if_empty(covered: bool, bounds: np.ndarray, view: str) -> None:
    """A picture of no pixel is a bake seen edge on (a flat mesh from the side or top): say
    which view shows it, rather than leave an empty picture to be taken for a failed bake."""
    if covered:
        return
    extent = np.asarray(bounds[1], np.float64) - np.asarray(bounds[0], np.float64)
    area = {v: abs(extent @ r) * abs(extent @ u) for v, (r, u, _) in VIEWS.items()}
    best = max(area, key=area.get)
    hint = f"; --view {best} shows it" if area[best] > 0 and best != view else ""
    warn(f"the {view} view shows nothing: the bake is flat in it (seen edge on){hint}")


def gif_delays(times) -> list:
    """Each frame's GIF delay in centiseconds (GIF's unit), the last frame held as long as the
    interval before it: rounded where each frame ends, not one by one, so that a 30 fps bake
    alternates 3 and 4 cs and plays at its own speed (33 ms each would be stored as 3 cs, 10%
    fast).  At least 2 cs each: browsers play shorter delays as 10 cs."""
    t = np.asarray(times, np.float64)
    last = t[-1] - t[-2] if len(t) > 1 else 0.1
    ends = np.round(100.0 * (np.append(t[1:], t[-1] + last) - t[0])).astype(np.int64)
    delays = np.diff(ends, prepend=0)
    if np.any(delays < 2):
        warn(f"frames {1 / float(np.min(np.diff(t))):.3g} per second apart play slower in a GIF, whose "
             "frames last at least 2 cs (50 per second): bake fewer with --fps for true speed")
    return [max(2, int(d)) for d in delays]


def check_gif(frames: int) -> None:
    """Refuse a GIF of more than MAX_GIF_FRAMES frames (before they are baked, where possible)."""
    if frames > MAX_GIF_FRAMES:
        raise UsageError(f"a GIF of {frames} frames (at most {MAX_GIF_FRAMES}): bake fewer with --fps, "
                         "--times or --start/--end")


def save(frames: Frames, path: str, count: int = SHEET_FRAMES, size=None, view: str = "front") -> dict:
    """Write a contact sheet (``.png``) or an animated GIF of every frame (``.gif``) to ``path``
    atomically; returns what was drawn."""
    from .writers.atomic import atomic_file

    if view not in VIEWS:
        raise UsageError(f"--view must be one of {', '.join(VIEWS)}, not {view!r}")
    lower = str(path).lower()
    if lower.endswith(".gif"):
        check_gif(len(frames.times))
        ims = gif_frames(frames, size or (512, 512), view)
        with atomic_file(path) as fh:
            ims[0].save(fh, format="GIF", save_all=True, append_images=ims[1:], loop=0,
                        duration=[10 * c for c in gif_delays(frames.times)], disposal=1, optimize=False)
        return {"frames": len(ims), "size": ims[0].size}
    if not lower.endswith(".png"):
        raise UsageError(f"{path}: name the picture .png (a contact sheet) or .gif (every frame)")
    sheet, cells, _ = contact_sheet(frames, count, size or SHEET_SIZE, view)
    with atomic_file(path) as fh:
        sheet.save(fh, format="PNG")
    return {"frames": len(cells), "size": sheet.size}


# -- error maps (compare --plot) -------------------------------------------------------------------
# viridis at 8 stops, linearly interpolated between them
_VIRIDIS = np.array([[68, 1, 84], [70, 50, 127], [54, 92, 141], [39, 127, 142], [31, 161, 135], [74, 194, 109],
                     [159, 218, 58], [253, 231, 37]], np.float64)


def colormap(x: np.ndarray) -> np.ndarray:
    """[..., 3] colours (0-255) of values ``x`` in [0, 1]."""
    t = np.clip(np.asarray(x, np.float64), 0, 1) * (len(_VIRIDIS) - 1)
    i = np.minimum(t.astype(np.int64), len(_VIRIDIS) - 2)
    u = (t - i)[..., None]
    return (1 - u) * _VIRIDIS[i] + u * _VIRIDIS[i + 1]


def errors_of(frames: Frames, other: dict) -> tuple[dict, np.ndarray]:
    """({key: [F, V]} distances from ``other``'s positions relative to each primitive's diagonal
    in ``frames``, [F] the largest per frame) over the primitives both have, alike in shape."""
    rel, per_frame = {}, np.zeros(len(frames.times))
    for key, a in frames.positions.items():
        b = other.get(key)
        if b is None or np.shape(b) != a.shape:
            continue
        flat = a.reshape(-1, 3).astype(np.float64)
        d = float(np.linalg.norm(flat.max(0) - flat.min(0))) or 1.0
        rel[key] = np.linalg.norm(a.astype(np.float64) - b, axis=-1) / d
        per_frame = np.maximum(per_frame, rel[key].max(axis=1, initial=0.0))
    if not rel:
        raise UsageError("the two bakes have no primitive in common to plot")
    return rel, per_frame


def error_map(frames: Frames, rel: dict, per_frame: np.ndarray, path: str, view: str = "front",
              size=(1100, 520), title: str = "") -> int:
    """Write ``path`` (PNG): the frame with the largest error, each vertex coloured by its
    relative error (``rel``: {key: [F, V]} from :func:`errors_of`), interpolated across the
    triangles, with a colour bar, beside a plot of the largest error per frame (``per_frame``
    [F]); returns that frame."""
    from .writers.atomic import atomic_file

    image_mod, draw_mod, font_mod = _pil()
    width, height = size
    f = int(np.argmax(per_frame)) if len(per_frame) else 0
    shown = Frames(frames.times, {k: frames.positions[k] for k in rel}, {k: frames.triangles[k] for k in rel})
    top = max((float(e[f].max(initial=0.0)) for e in rel.values()), default=0.0)
    scale = top if top > 0 else 1.0
    colours = {k: colormap(rel[k][f] / scale) for k in rel}
    side = min(width // 2, height - 60)
    camera = Camera(shown.bounds(), side, side, view)
    pic, _ = render(shown, f, camera, colours)
    im = image_mod.new("RGB", (width, height), BACKGROUND)
    draw = draw_mod.Draw(im)
    font = font_mod.load_default(size=12)
    im.paste(image_mod.fromarray(pic), (10, 40))
    draw.text((10, 6), (title + "  " if title else "") + f"frame {f} (t = {frames.times[f]:.4g} s): "
              f"vertex error / diagonal", fill=(0, 0, 0), font=font)
    bx = 20 + side  # the colour bar
    for y in range(side):
        draw.line([(bx, 40 + y), (bx + 14, 40 + y)], fill=tuple(int(c) for c in colormap(1 - y / max(1, side - 1))))
    draw.text((bx + 18, 36), f"{top:.3g}", fill=(0, 0, 0), font=font)
    draw.text((bx + 18, 34 + side), "0", fill=(0, 0, 0), font=font)
    px0, py0, px1, py1 = bx + 80, 40, width - 20, 40 + side  # the per-frame plot
    draw.rectangle([px0, py0, px1, py1], outline=(0, 0, 0))
    peak = float(per_frame.max(initial=0.0)) or 1.0
    if len(per_frame) > 1:
        xs = px0 + (px1 - px0) * np.arange(len(per_frame)) / (len(per_frame) - 1)
        ys = py1 - (py1 - py0) * per_frame / peak
        draw.line(list(zip(xs.tolist(), ys.tolist())), fill=(200, 30, 30), width=2)
    draw.text((px0, 6), "largest error per frame / diagonal", fill=(0, 0, 0), font=font)
    draw.text((px0 + 2, py0 + 2), f"{peak:.3g}", fill=(0, 0, 0), font=font)
    draw.text((px0, py1 + 4), f"{frames.times[0]:.3g} s", fill=(0, 0, 0), font=font)
    draw.text((px1 - 50, py1 + 4), f"{frames.times[-1]:.3g} s", fill=(0, 0, 0), font=font)
    with atomic_file(path) as fh:
        im.save(fh, format="PNG")
    return f
