"""Pictures of a bake: contact sheets, animated GIFs and error maps, drawn on the CPU by
:mod:`gltfbake.render.raster` and laid out, labelled and encoded with Pillow (the ``[preview]`` extra:
it writes PNG and GIF and has a font; matplotlib would cost seconds to import and draw a
100,000-triangle frame much slower than a depth buffer does).

Every frame of a picture uses one camera, framing the bounding box of the frames it draws (all
of them, all primitives), so motion shows as motion; only the frames drawn are baked, and a GIF
is written a frame at a time.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import GltfError, UsageError, warn
from .raster import VIEWS, Camera, owners, rasterize, shade

BACKGROUND = (255, 255, 255)
MESH = np.array([178.0, 190.0, 214.0])
LABEL = 16  # pixels of each cell's label strip
TEXT = (40, 40, 40)  # the labels' colour
SHEET_SIZE = (1024, 768)
SHEET_FRAMES = 12
MAX_GIF_FRAMES = 3000  # a GIF of every baked frame: more than this is a request for a film


def pillow():
    try:
        from PIL import Image, ImageDraw, ImageFont
    except ImportError:
        raise UsageError('pictures need Pillow: pip install "gltfbake[preview]"') from None
    return Image, ImageDraw, ImageFont


def parse_size(text: str) -> tuple[int, int]:
    w, sep, h = text.lower().partition("x")
    if not (sep and w.isascii() and h.isascii() and w.isdigit() and h.isdigit()
            and 16 <= int(w) <= 8192 and 16 <= int(h) <= 8192):
        raise UsageError(f"--size {text!r}: give WxH in pixels, each 16 to 8192 (e.g. 1024x768)")
    return int(w), int(h)


def picture_kind(path) -> str:
    """"gif" or "png" from ``path``'s extension; anything else is refused (before any baking)."""
    lower = str(path).lower()
    for kind in ("gif", "png"):
        if lower.endswith("." + kind):
            return kind
    raise UsageError(f"{path}: name the picture .png (a contact sheet) or .gif (every frame)")


def drawn(kind: str, count: int | None, frames: int) -> np.ndarray:
    """The indices of the frames a picture draws: ``count`` evenly spaced ones (None: every one
    for a GIF, :data:`SHEET_FRAMES` for a contact sheet)."""
    if count is None:
        return np.arange(frames) if kind == "gif" else pick(SHEET_FRAMES, frames)
    return pick(count, frames)


# What drawing and encoding one picture (a GIF frame, or a sheet) holds per pixel, measured:
# the depth buffer (raster.PIXEL_BYTES), the RGB drawing, its label strip, Pillow's palette
# image and the last frame's to find what changed.  Beyond it, one block of candidates
# (raster.CANDIDATES: about 400 MB) and Pillow's encoder: the constant the README names.
WORK_BYTES_PER_PIXEL = 48


def picture_bytes(kind: str, size, frames: int) -> int:
    """Bytes a picture of ``frames`` frames of ``size`` (w, h) costs: one being drawn, and the
    file (a GIF frame is never more than its RGB pixels; a sheet is one picture)."""
    w, h = size
    return w * h * WORK_BYTES_PER_PIXEL + w * h * 3 * (frames if kind == "gif" else 1)


def check_picture(kind: str, size, frames: int, baked_bytes: int, limit: int | None) -> None:
    """Refuse, before anything is baked or drawn, a picture that with the ``baked_bytes`` of the
    frames it draws would exceed ``limit`` bytes (None: no limit)."""
    if kind == "gif":
        check_gif(frames)
    total = picture_bytes(kind, size, frames) + baked_bytes
    if limit is not None and total > limit:
        what = f"a GIF of {frames} frames" if kind == "gif" else "a contact sheet"
        raise UsageError(f"{what} at {size[0]}x{size[1]} would hold {total / 2**30:.1f} GiB with its frames; the "
                         f"limit is {limit / 2**30:.3g} GiB (--max-output-gb): draw fewer or smaller frames")


class Frames:
    """What a picture draws: times [F], and per primitive positions [F, V, 3] and triangles [T, 3]."""

    def __init__(self, times, positions: dict, triangles: dict, name: str | None = None):
        self.times = np.asarray(times, np.float64)
        self.positions, self.triangles, self.name = positions, triangles, name
        if not positions:
            raise GltfError("nothing to draw: the bake has no primitives", None, name)
        if not len(self.times):
            raise GltfError("nothing to draw: the bake has no frames", None, name)

    def subset(self, chosen) -> Frames:
        """These frames at indices ``chosen`` only (the same object when that is all of them)."""
        chosen = np.asarray(chosen, np.int64)
        if len(chosen) == len(self.times):
            return self
        return Frames(self.times[chosen], {k: p[chosen] for k, p in self.positions.items()}, self.triangles,
                      self.name)

    def bounds(self) -> np.ndarray:
        """[2, 3]: min and max over every frame and primitive of the finite vertices (a vertex
        with a NaN or an infinite coordinate is not drawn, so it does not frame the view)."""
        lo, hi, bad = np.full(3, np.inf), np.full(3, -np.inf), 0
        for p in self.positions.values():
            step = max(1, (1 << 20) // max(1, p.shape[1]))  # a block of vertex-frames at a time
            for s in range(0, len(p), step):
                block = p[s:s + step].reshape(-1, 3)
                finite = np.isfinite(block).all(axis=1)
                bad += int(len(finite) - np.count_nonzero(finite))
                lo = np.fmin(lo, np.where(finite[:, None], block, np.inf).min(0, initial=np.inf))
                hi = np.fmax(hi, np.where(finite[:, None], block, -np.inf).max(0, initial=-np.inf))
        if not np.all(lo <= hi):
            none = not any(p.shape[1] for p in self.positions.values())
            raise GltfError(f"nothing to draw: {'the bake has no vertices' if none else 'no vertex is finite'}", None,
                            self.name)
        if bad:
            warn(f"{bad} vertex-frame(s) have a NaN or an infinite coordinate: they frame nothing, and the "
                 "triangles that use them are not drawn", None, self.name)
        return np.array([lo, hi], np.float64)

    @classmethod
    def from_npz(cls, path, loaded=None, animation=None):
        """The frames of an NPZ bake: of its clip ``animation`` names (:func:`npz_clip`; None: its
        first); ``loaded``: its (times, {key: positions}) when the caller has read them already
        (only the triangles are read then)."""
        import os

        name = os.path.basename(os.fspath(path))
        times, prims = npz_clip(path, animation)[:2] if loaded is None else loaded
        tris = {}
        with np.load(path, allow_pickle=False) as d:
            for key in prims:
                if f"{key}/indices" not in d.files:
                    raise UsageError(f"{path}: {key} has no indices member: cannot draw it")
                t = d[f"{key}/indices"]
                if t.ndim != 2 or t.shape[1] != 3 or t.dtype.kind not in "iu":
                    raise GltfError(f"'{key}/indices' must be integers [T, 3] (a triangle a row), is {t.dtype} "
                                    f"{t.shape}", None, name)
                tris[key] = t.astype(np.int64)
                if tris[key].size and (tris[key].min() < 0 or tris[key].max() >= prims[key].shape[1]):
                    raise UsageError(f"{path}: {key}/indices name vertices it does not have")
        return cls(times, prims, tris, name)

    @classmethod
    def from_bake(cls, result):
        return cls(result.times, {k: p.positions for k, p in result.primitives.items()},
                   {k: np.asarray(p.indices, np.int64) for k, p in result.primitives.items()})

    @classmethod
    def from_job(cls, job, chosen) -> Frames:
        """Frames ``chosen`` (sorted indices) of a :class:`gltfbake.bake.Bake`, and only those:
        each is evaluated with the kernel group of frames that holds it, so its bytes are those
        of the whole bake's frame."""
        chosen = np.asarray(chosen, np.int64)
        if len(chosen) == len(job.times):
            return cls.from_bake(job.result())
        g, total = job.group_frames, len(job.times)
        groups = chosen // g * g
        positions = {}
        for start in np.unique(groups):
            got = job.frames(int(start), min(total, int(start) + g))
            at = np.flatnonzero(groups == start)
            for key, (pos, _) in got.items():
                if key not in positions:
                    positions[key] = np.empty((len(chosen),) + pos.shape[1:], np.float32)
                positions[key][at] = pos[chosen[at] - start]
            if job.progress:
                job.progress(int(at[-1]) + 1, len(chosen))
        return cls(job.times[chosen], positions, {pr.key: np.asarray(pr.geom.triangles, np.int64) for pr in job.prims})


def npz_clip(path, animation=None) -> tuple:
    """(times, {key: positions}, clip name or None) of the clip of the NPZ at ``path`` that
    ``animation`` names, as ``bake -a`` names a clip (its name, then its index, ``none`` the rest
    pose; None: the first), keyed as the NPZ names its members; the name where the NPZ holds
    several.  A clip it does not hold is a usage error listing those it does."""
    from ..formats.npz_reader import read_npz

    clips = read_npz(path)
    chosen = clips[0] if animation is None else _named_clip(clips, str(animation), str(path))
    if chosen.label is None:
        return chosen.times, chosen.positions, None
    return chosen.times, {f"{chosen.label}/{k}": p for k, p in chosen.positions.items()}, chosen.label


def _clip_index(clip, n: int) -> int:
    """The source's index of ``clip`` (the ``n``-th of its NPZ) as its manifest records it."""
    rec = clip.animation
    index = rec.get("index") if isinstance(rec, dict) else None
    return index if isinstance(index, int) and not isinstance(index, bool) else n


def _named_clip(clips: list, wanted: str, file: str):
    from ..defaults import clip_index
    from ..errors import ParameterError

    for c in clips:  # (by its label in the NPZ, or by the name its source gave it: 'a/b' is labelled a_b)
        source_name = c.animation.get("name") if isinstance(c.animation, dict) else None
        if wanted in (c.name, source_name) or (wanted.lower() == "none" and c.label is None and c.animation is None):
            return c
    index = clip_index(wanted)
    if index is not None:
        for n, c in enumerate(clips):
            if _clip_index(c, n) == index:
                return c
    available = ", ".join(f"{_clip_index(c, n)} ({c.name!r})" if c.name is not None else f"{n} (unnamed)"
                          for n, c in enumerate(clips))
    what = f"animation {wanted} does not exist" if index is not None else f"no animation named {wanted!r}"  # (bake's)
    raise ParameterError("{file}: {text}", "animation", file=file, text=f"{what}; available: {available}")


def frames_to_draw(job, kind: str, count: int, size, limit: int | None) -> Frames:
    """The frames of ``job`` a picture of ``kind`` draws, checked against ``limit`` (the
    picture and the baked frames together) before any of them is baked."""
    chosen = drawn(kind, count, len(job.times))
    if kind == "gif":
        check_gif_times(job.times[chosen])
    check_picture(kind, size or DEFAULT_SIZES[kind], len(chosen), len(chosen) * job.frame_bytes, limit)
    return Frames.from_job(job, chosen)


def render(frames: Frames, f: int, camera: Camera, colours: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(image [h, w, 3] uint8, coverage [h, w] bool) of frame ``f``: every primitive together,
    flat-shaded (``colours``: {key: [V, 3]} colours per vertex, interpolated, unshaded)."""
    points, tris, shades = _scene(frames, f, camera)
    if colours is None:
        cols = shades[:, None] * MESH
    else:  # data, drawn unshaded: per vertex [V, 3], interpolated across each triangle
        cols = np.concatenate([colours[key][frames.triangles[key]] for key in frames.positions])
    image, owner = rasterize(camera.project(points), tris, cols, camera.width, camera.height, BACKGROUND, scratch=True)
    return image, owner >= 0


def _scene(frames: Frames, f: int, camera: Camera) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Frame ``f``'s points [V, 3], triangles [T, 3] and flat shades [T] of every primitive together."""
    pts, tris, shades = [], [], []
    offset = 0
    for key, pos in frames.positions.items():
        t = frames.triangles[key]
        p = pos[f].astype(np.float64)
        shades.append(shade(p, t, camera))
        pts.append(p)
        tris.append(t + offset)
        offset += len(p)
    return np.concatenate(pts), np.concatenate(tris), np.concatenate(shades)


# A GIF's one palette, made from what its pictures hold: 65 greys from the labels' colour to the
# background (their antialiasing; the last is the background), then the mesh's colour at 191
# shades of [0.2, 1] (shade's range; under one level of 8-bit colour apart).  Frames are drawn in
# its indices: mapping RGB frames to a palette, adaptive or fixed, was most of a GIF's time.
GIF_GREYS, GIF_SHADES = 65, 191


def gif_palette() -> bytes:
    """The RGB bytes of the GIF palette (above)."""
    greys = np.linspace(0.0, 1.0, GIF_GREYS)[:, None] * (np.array(BACKGROUND, np.float64) - TEXT) + TEXT
    ramp = np.linspace(0.2, 1.0, GIF_SHADES)[:, None] * MESH
    return np.rint(np.concatenate([greys, ramp])).astype(np.uint8).tobytes()


def render_indexed(frames: Frames, f: int, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """(palette indices [h, w] uint8 of :func:`gif_palette`, coverage [h, w] bool) of frame
    ``f``, flat-shaded as :func:`render` draws it, each triangle's shade the nearest of the
    palette's (within half a level of 8-bit colour of the RGB picture)."""
    points, tris, shades = _scene(frames, f, camera)
    shades = np.where(np.isfinite(shades), shades, 1.0)  # (a triangle with a NaN corner is not drawn)
    level = GIF_GREYS + np.rint((np.clip(shades, 0.2, 1.0) - 0.2) * ((GIF_SHADES - 1) / 0.8))
    owner = owners(camera.project(points), tris, camera.width, camera.height, scratch=True)
    lut = np.concatenate([level, [GIF_GREYS - 1]]).astype(np.uint8)  # (owner -1, the last: the background)
    return lut[owner], owner >= 0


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


def contact_sheet(frames: Frames, count: int = SHEET_FRAMES, size=SHEET_SIZE, view: str = "front", progress=None):
    """A Pillow image of ``count`` evenly spaced frames in a grid, each labelled with its time;
    returns (image, [(frame index, (x0, y0, x1, y1) of its drawing area)])."""
    image_mod, draw_mod, font_mod = pillow()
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
        draw.text((x + 3, y + 1), f"t = {frames.times[f]:.3f} s", fill=TEXT, font=font)
        cells.append((int(f), (x, y + LABEL, x + cw, y + ch)))
        if progress:
            progress(n + 1, len(chosen))
    _warn_if_empty(covered, bounds, view)
    return sheet, cells, camera


def _ordered(fn, items, threads: int):
    """``fn(item)`` for each of ``items`` in order, on ``threads`` worker threads with a few
    items ahead at most (so memory stays that of a few frames); the pool stops with the caller's
    iteration."""
    if threads <= 1:
        yield from map(fn, items)
        return
    from collections import deque
    from concurrent.futures import ThreadPoolExecutor

    pool = ThreadPoolExecutor(threads, thread_name_prefix="gltfbake-preview")
    try:
        ahead: deque = deque()
        for item in items:
            ahead.append(pool.submit(fn, item))
            if len(ahead) > 2 * threads:
                yield ahead.popleft().result()
        while ahead:
            yield ahead.popleft().result()
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _threads() -> int:
    """The kernel's thread count, or one under an address-space limit (RLIMIT_AS): each thread
    reserves a stack and a malloc arena, tens of MB of address space that a tight limit has
    not got (Pillow's quantiser then fails to allocate)."""
    from ..skin.kernel import default_threads

    try:
        import resource

        if resource.getrlimit(resource.RLIMIT_AS)[0] != resource.RLIM_INFINITY:
            return 1
    except (ImportError, AttributeError, ValueError, OSError):  # (no RLIMIT_AS on this system)
        pass
    return default_threads()


def gif_frames(frames: Frames, size=(512, 512), view: str = "front", progress=None):
    """Paletted Pillow images (:func:`gif_palette`), one per baked time, made as they are asked
    for (a GIF is written a frame at a time), each labelled with its time (so no two are the
    same picture: GIF writers merge identical consecutive frames).  The frames are drawn a few
    ahead on the kernel's thread count (each frame's pixels are its own: the same pictures in
    any order)."""
    image_mod, draw_mod, font_mod = pillow()
    width, height = size
    bounds = frames.bounds()
    camera = Camera(bounds, width, height - LABEL, view)
    font = font_mod.load_default(size=12)
    palette = gif_palette()
    covered = False
    drawn_frames = _ordered(lambda f: render_indexed(frames, f, camera), range(len(frames.times)), _threads())
    for f, (body, cover) in enumerate(drawn_frames):
        covered = covered or bool(cover.any())
        label = image_mod.new("L", (width, LABEL), BACKGROUND[0])
        draw_mod.Draw(label).text((3, 1), f"t = {frames.times[f]:.3f} s  ({f + 1}/{len(frames.times)})",
                                  fill=TEXT[0], font=font)  # (here, not in the workers: one font object)
        grey = (np.asarray(label, np.float64) - TEXT[0]) * ((GIF_GREYS - 1) / (BACKGROUND[0] - TEXT[0]))
        im = image_mod.fromarray(np.concatenate([np.rint(np.clip(grey, 0, GIF_GREYS - 1)).astype(np.uint8), body]), "P")
        im.putpalette(palette)
        if progress:
            progress(f + 1, len(frames.times))
        yield im
    _warn_if_empty(covered, bounds, view)


def _warn_if_empty(covered: bool, bounds: np.ndarray, view: str) -> None:
    """A picture of no pixel is a bake seen edge on (a flat mesh from the side or top): say
    which view shows it, rather than leave an empty picture to be taken for a failed bake."""
    if covered:
        return
    extent = np.asarray(bounds[1], np.float64) - np.asarray(bounds[0], np.float64)
    area = {v: abs(extent @ r) * abs(extent @ u) for v, (r, u, _) in VIEWS.items()}
    best = max(area, key=area.__getitem__)
    hint = f"; --view {best} shows it" if area[best] > 0 and best != view else ""
    warn(f"the {view} view shows nothing: the bake is flat in it (seen edge on){hint}")


MAX_DELAY_CS = 65535  # a GIF frame's delay is 16 bits of hundredths of a second


def gif_delays(times) -> list:
    """Each frame's GIF delay in milliseconds (whole centiseconds, GIF's unit), the last frame
    held as long as the interval before it: rounded where each frame ends, not one by one, so
    that a 30 fps bake alternates 3 and 4 cs and plays at its own speed (33 ms each would be
    stored as 3 cs, 10% fast).  At least 2 cs each (browsers play shorter delays as 10 cs), at
    most the GIF's 655.35 s.  A warning says where the typical step (the median) is under 2 cs,
    so that the GIF plays slower than the bake (one short step, such as a clip's end just past
    its last grid point, is lengthened without one), and where a frame had to be shortened.
    ``times`` must increase (:func:`check_gif_times`)."""
    t = np.asarray(times, np.float64)
    check_gif_times(t)
    last = t[-1] - t[-2] if len(t) > 1 else 0.1
    ends = np.round(100.0 * (np.append(t[1:], t[-1] + last) - t[0])).astype(np.int64)
    delays = np.diff(ends, prepend=0)
    typical = float(np.median(np.diff(t))) if len(t) > 1 else last
    if typical < 0.02 * (1 - 1e-9):  # (50 fps's steps, 1/50 s as floats, are not under it)
        warn(f"frames {1 / typical:.3g} per second apart play slower in a GIF, whose "
             "frames last at least 2 cs (50 per second): bake fewer with --fps for true speed")
    if np.any(delays > MAX_DELAY_CS):
        warn(f"{int(np.count_nonzero(delays > MAX_DELAY_CS))} GIF frame(s) last longer than a GIF can hold "
             f"({MAX_DELAY_CS / 100:g} s): they are shown for {MAX_DELAY_CS / 100:g} s")
    return [10 * int(d) for d in np.clip(delays, 2, MAX_DELAY_CS)]


def check_gif_times(times) -> None:
    """Refuse a GIF of times that do not increase: it plays its frames in order, each for its step
    to the next, and equal or decreasing times have none (a contact sheet draws any times)."""
    t = np.asarray(times, np.float64)
    back = np.flatnonzero(np.diff(t) <= 0)
    if len(back):
        i = int(back[0])
        raise UsageError(f"a GIF's frames last their time steps, so its times must increase; frame {i + 1} is at "
                         f"{t[i]:g} s and frame {i + 2} at {t[i + 1]:g} s: draw these times as a contact sheet (.png)")


def check_gif(frames: int) -> None:
    """Refuse a GIF of more than MAX_GIF_FRAMES frames (before they are baked, where possible)."""
    if frames > MAX_GIF_FRAMES:
        raise UsageError(f"a GIF of {frames} frames (at most {MAX_GIF_FRAMES}): draw fewer with --frames, or bake "
                         "fewer with --fps, --times or --start/--end")


def write_gif(fh, images, delays: list) -> None:
    """Write the animated GIF of ``images`` (an iterable of paletted Pillow images) to ``fh`` a
    frame at a time, holding only the frame before: the bytes Pillow's ``save_all`` writes of
    them (after the first frame, only the box that changed, with a copy of its palette), which
    holds them all."""
    from PIL import GifImagePlugin, ImageChops

    info = {"loop": 0, "disposal": 1, "optimize": False}
    pending: tuple[Any, tuple[int, int, int, int] | None, dict[str, Any]] | None = None
    previous = None
    for n, im in enumerate(images):
        frame_info = {**info, "duration": delays[n]}
        bbox = None
        if previous is not None:
            same = bytes(previous.palette.palette) == bytes(im.palette.palette)
            a, b = (previous, im) if same else (previous.convert("RGB"), im.convert("RGB"))
            bbox = ImageChops.subtract_modulo(b, a).getbbox(alpha_only=False)
            del a, b
            if not bbox:  # as Pillow does: an unchanged frame lengthens the one before
                assert pending is not None  # set with ``previous``, on the first frame
                pending[2]["duration"] += frame_info["duration"]
                continue
        if pending is not None:
            _write_gif_frame(fh, GifImagePlugin, *pending)
        pending, previous = (im, bbox, frame_info), im
    assert pending is not None  # the caller draws a lone frame itself: here there are several
    _write_gif_frame(fh, GifImagePlugin, *pending)
    fh.write(b";")


def _write_gif_frame(fh, gif, im, bbox, info) -> None:
    if bbox is None:  # the first frame: the file's header and its palette
        header, _ = gif.getheader(im, None, dict(info))
        fh.write(b"".join(header))
        offset = (0, 0)
    else:
        info = {**info, "include_color_table": True}
        if bbox != (0, 0, *im.size):
            im = im.crop(bbox)
        offset = bbox[:2]
    fh.write(b"".join(gif.getdata(im, offset, **info)))


DEFAULT_SIZES = {"gif": (512, 512), "png": SHEET_SIZE}


def save(frames: Frames, path: str, count: int | None = None, size=None, view: str = "front",
         limit: int | None = None, progress=None) -> dict:
    """Write a contact sheet (``.png``) or an animated GIF (``.gif``) of ``count`` evenly spaced
    frames (None: :data:`SHEET_FRAMES` on a sheet, every frame in a GIF) to ``path``
    atomically; returns what was drawn.  ``limit``: refuse a picture that with the frames it
    draws would exceed this many bytes (:func:`check_picture`), before drawing; ``progress``:
    called with (frames drawn, frames to draw).  The camera
    frames the frames drawn (every one for a GIF)."""
    from ..io.atomic import atomic_file

    if view not in VIEWS:
        raise UsageError(f"--view must be one of {', '.join(VIEWS)}, not {view!r}")
    kind = picture_kind(path)
    size = size or DEFAULT_SIZES[kind]
    chosen = drawn(kind, count, len(frames.times))
    frames = frames.subset(chosen)
    check_picture(kind, size, len(chosen), sum(p.nbytes for p in frames.positions.values()), limit)
    if kind == "gif":
        delays = gif_delays(frames.times)
        with atomic_file(path) as fh:
            if len(frames.times) == 1:  # (Pillow writes a lone frame otherwise: interlaced)
                (only,) = gif_frames(frames, size, view, progress)  # (to its end: the empty view's warning)
                only.save(
                    fh, format="GIF", save_all=True, loop=0, duration=delays, disposal=1, optimize=False)
            else:
                write_gif(fh, gif_frames(frames, size, view, progress), delays)
        return {"frames": len(frames.times), "size": size}
    sheet, cells, _ = contact_sheet(frames, len(frames.times), size, view, progress)  # (the frames chosen)
    with atomic_file(path) as fh:
        sheet.save(fh, format="PNG")
    return {"frames": len(cells), "size": sheet.size}


# -- error maps (compare --plot) -------------------------------------------------------------------
# viridis at 8 stops, linearly interpolated between them
_VIRIDIS = np.array([[68, 1, 84], [70, 50, 127], [54, 92, 141], [39, 127, 142], [31, 161, 135], [74, 194, 109],
                     [159, 218, 58], [253, 231, 37]], np.float64)


def colormap(x: np.ndarray | float) -> np.ndarray:
    """[..., 3] colours (0-255) of values ``x`` in [0, 1] (NaN: the top colour, as bad as it gets)."""
    t = np.clip(np.nan_to_num(np.asarray(x, np.float64), nan=1.0), 0, 1) * (len(_VIRIDIS) - 1)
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
    from ..io.atomic import atomic_file

    image_mod, draw_mod, font_mod = pillow()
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
