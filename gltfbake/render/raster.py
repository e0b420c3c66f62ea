"""A small software rasteriser for preview pictures: flat-shaded triangles with a depth buffer,
vectorised over triangles and pixels (no display, no GPU, only numpy).

Orthographic views (``front`` looks down -Z, ``side`` down -X, ``top`` down -Y, glTF's +Y up),
pixel centres at half-integers; a pixel belongs to a triangle when its centre is inside or on an
edge; the nearest triangle at a pixel wins (a real depth test, so a back triangle never covers a
front one).  Triangles are rasterised in blocks grouped by the size of their screen bounding box,
so a mesh of many small triangles costs a few candidate pixels each.
"""
from __future__ import annotations

import threading

import numpy as np

VIEWS = {  # (right, up, towards the viewer) axes of each view, in glTF's Y-up world
    "front": (np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), np.array([0, 0, 1.0])),
    "side": (np.array([0, 0, -1.0]), np.array([0, 1.0, 0]), np.array([1.0, 0, 0])),
    "top": (np.array([1.0, 0, 0]), np.array([0, 0, -1.0]), np.array([0, 1.0, 0])),
}
def _native():
    """The C loop of :mod:`gltfbake.skin.kernel`'s optional module, where it is built and has it
    (GLTFBAKE_KERNEL=numpy turns it off, as for the skinning epilogue): None otherwise."""
    from ..skin import kernel

    if kernel.native_epilogue(np.float32) and hasattr(kernel.NATIVE, "raster"):
        return kernel.NATIVE
    return None


CANDIDATES = 1 << 22  # candidate pixels tested at once (a block's temporaries: about 400 MB at most)


class Camera:
    """An orthographic camera framing ``bounds`` ([2, 3] min and max) in a ``width`` x
    ``height`` pixel area with a margin, the same for every frame of a bake."""

    def __init__(self, bounds: np.ndarray, width: int, height: int, view: str = "front", margin: float = 0.06):
        if view not in VIEWS:
            raise ValueError(f"view must be one of {', '.join(VIEWS)}, not {view!r}")
        self.right, self.up, self.toward = VIEWS[view]
        self.width, self.height = int(width), int(height)
        lo, hi = np.asarray(bounds[0], np.float64), np.asarray(bounds[1], np.float64)
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        u, v = corners @ self.right, corners @ self.up
        self.centre = np.array([(u.min() + u.max()) / 2, (v.min() + v.max()) / 2])
        du, dv = u.max() - u.min(), v.max() - v.min()
        tiny = max(du, dv) * 1e-9 + 1e-30  # a flat (or point-like) bake is framed by its other extent
        self.scale = min((1 - 2 * margin) * self.width / max(du, tiny), (1 - 2 * margin) * self.height / max(dv, tiny))

    def project(self, points: np.ndarray) -> np.ndarray:
        """[N, 3] world points as [N, 3] (x pixels right, y pixels down, depth: smaller is nearer)."""
        p = np.asarray(points, np.float64)
        x = (p @ self.right - self.centre[0]) * self.scale + self.width / 2
        y = self.height / 2 - (p @ self.up - self.centre[1]) * self.scale
        return np.stack([x, y, -(p @ self.toward)], axis=1)


def shade(points: np.ndarray, triangles: np.ndarray, camera: Camera) -> np.ndarray:
    """Flat shading per triangle [T] in [0.2, 1]: the light comes from the viewer."""
    a, b, c = (points[triangles[:, k]].astype(np.float64) for k in range(3))
    n = np.cross(b - a, c - a)
    length = np.linalg.norm(n, axis=1)
    cos = np.abs(n @ camera.toward) / np.where(length > 0, length, 1.0)
    return 0.2 + 0.8 * cos


def rasterize(screen: np.ndarray, triangles: np.ndarray, colours: np.ndarray, width: int, height: int,
              background=(255, 255, 255), scratch: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(image [height, width, 3] uint8, triangle index per pixel [height, width], -1 where none)
    of triangles [T, 3] over ``screen`` points [V, 3] (from :meth:`Camera.project`), nearest
    first, each filled with its colour ``colours`` [T, 3] (0-255), or, given per-corner colours
    [T, 3 corners, 3], with those interpolated across it (barycentric, as a GPU interpolates a
    varying in an orthographic view).  ``scratch``: as for :func:`owners`.

    Memory: :data:`PIXEL_BYTES` per pixel (the depth buffer, the owners, the image; twice that
    for per-corner colours) and the candidates of one block (:data:`CANDIDATES`), whatever the
    mesh's depth complexity: every block is resolved into the depth buffer at once."""
    buf = _resolve(screen, triangles, width, height, np.ndim(colours) == 3, scratch)
    return buf.image(colours, background).reshape(height, width, 3), buf.owner.reshape(height, width)


def owners(screen: np.ndarray, triangles: np.ndarray, width: int, height: int, scratch: bool = False) -> np.ndarray:
    """The triangle index per pixel [height, width] (-1 where none) that :func:`rasterize`
    gives, without an image.  ``scratch``: the buffers are this thread's, kept from its last
    call, and the owners returned are one of them (valid until the thread's next call): a
    picture a frame costs fresh pages otherwise, on some machines more than the drawing."""
    return _resolve(screen, triangles, width, height, False, scratch).owner.reshape(height, width)


def _resolve(screen, triangles, width: int, height: int, smooth: bool, scratch: bool) -> _Buffers:
    """The depth buffer of ``triangles`` over ``screen`` points, every triangle resolved."""
    tri = np.asarray(triangles, np.int64)
    q = np.ascontiguousarray(np.asarray(screen, np.float64)[tri].transpose(1, 2, 0))  # [3 corners, 3 axes, T]
    (ax, ay, _), (bx, by, _), (cx, cy, _) = q
    with np.errstate(invalid="ignore"):  # (a triangle with a NaN corner gets a box it is not drawn in: see finite)
        x0 = np.clip(np.ceil(np.minimum(np.minimum(ax, bx), cx) - 0.5), 0, width - 1).astype(np.int64)
        x1 = np.clip(np.floor(np.maximum(np.maximum(ax, bx), cx) - 0.5), -1, width - 1).astype(np.int64)
        y0 = np.clip(np.ceil(np.minimum(np.minimum(ay, by), cy) - 0.5), 0, height - 1).astype(np.int64)
        y1 = np.clip(np.floor(np.maximum(np.maximum(ay, by), cy) - 0.5), -1, height - 1).astype(np.int64)
        area = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
    finite = np.isfinite(q).all(axis=(0, 1))
    live = np.flatnonzero((x1 >= x0) & (y1 >= y0) & (area != 0) & finite)
    buf = (_Buffers.scratch if scratch else _Buffers)(width * height, smooth)
    native = _native()
    if native is not None:  # the same pixels, every box's pixels tested in one pass
        box = np.stack([x0[live], x1[live], y0[live], y1[live]])
        native.raster(np.ascontiguousarray(q[:, :, live]), 1.0 / area[live], box, live.astype(np.int64), width,
                      buf.depth, buf.owner, buf.bary)
        return buf
    # blocks of triangles whose bounding boxes hold at most CANDIDATES pixels between them (one
    # triangle's box is at most the picture)
    boxes = np.cumsum((x1[live] - x0[live] + 1) * (y1[live] - y0[live] + 1))
    start = 0
    while start < len(live):
        stop = max(start + 1, int(np.searchsorted(boxes, (boxes[start - 1] if start else 0) + CANDIDATES, "right")))
        g = live[start:stop]
        _draw(buf, q[:, :, g], g, x0[g], x1[g], y0[g], y1[g], 1.0 / area[g], width)
        start = stop
    return buf


# A row's candidate pixels reach MARGIN pixels beyond where its edges cross it, so that rounding
# cannot drop a pixel the inside test would pass; an edge too near horizontal for that bound
# (rise below EDGE_RISE * extent**2 pixels) bounds no row, and every pixel of the box is tried.
MARGIN = 1.0 / 16
EDGE_RISE = 1e-10


def _row_spans(q, x0, x1, y0, y1, sign):
    """The candidate pixels of triangles ``q`` [3 corners, 3 axes, T] row by row: (triangle of
    each row, its y, first x, last x) over every row of each box.  A superset of the pixels whose
    centres the inside test passes: each edge bounds a row on the side it faces, by where it
    crosses the row's centre line, widened by MARGIN."""
    rows = y1 - y0 + 1
    owner = np.repeat(np.arange(len(x0)), rows)
    py = y0[owner] + (np.arange(len(owner)) - np.repeat(np.cumsum(rows) - rows, rows))
    cy = py + 0.5
    lo = np.full(len(owner), -np.inf)
    hi = np.full(len(owner), np.inf)
    xs, ys = q[:, 0], q[:, 1]
    extent = np.maximum(xs.max(0) - xs.min(0), ys.max(0) - ys.min(0)) + 1.0
    for a, b in ((1, 2), (2, 0), (0, 1)):  # the edges of w0, w1 and w2 = 1 - w0 - w1
        ax, ay, bx, by = xs[a], ys[a], xs[b], ys[b]
        rise = ay - by  # the edge function of (a, b) at (cx, cy) is rise * (cx - where it crosses)
        usable = np.abs(rise) >= EDGE_RISE * extent * extent / MARGIN
        slope = np.where(usable, (bx - ax) / np.where(usable, by - ay, 1.0), 0.0)
        with np.errstate(over="ignore", invalid="ignore"):
            cross = ax[owner] + (cy - ay[owner]) * slope[owner]
        facing = (sign * np.where(usable, rise, 0.0))[owner]  # > 0: inside is cx >= cross; < 0: cx <= cross
        np.fmax(lo, np.where(facing > 0, cross, -np.inf), out=lo)  # (fmax: a NaN bounds nothing)
        np.fmin(hi, np.where(facing < 0, cross, np.inf), out=hi)
    right = (x1[owner] + 1).astype(np.float64)
    first = np.maximum(x0[owner], np.ceil(np.clip(lo - MARGIN - 0.5, -1.0, right)).astype(np.int64))
    last = np.minimum(x1[owner], np.floor(np.clip(hi + MARGIN - 0.5, -1.0, right)).astype(np.int64))
    return owner, py, first, last


def _draw(buf, q, ids, x0, x1, y0, y1, inv, width) -> None:
    """Test the candidate pixels of triangles ``q`` [3 corners, 3 axes, T] (ids ``ids``) and
    resolve those inside into ``buf``: barycentric weights from the edge functions, positive
    inside for either winding (the arithmetic of one pixel whatever the rest: the same bits)."""
    owner, py, first, last = _row_spans(q, x0, x1, y0, y1, np.sign(inv))
    count = np.maximum(last - first + 1, 0)
    row = np.repeat(np.arange(len(owner)), count)
    px = first[row] + (np.arange(len(row)) - np.repeat(np.cumsum(count) - count, count))
    t = owner[row]
    cx, cy = px + 0.5, py[row] + 0.5
    (ax, ay, az), (bx, by, bz), (qx, qy, qz) = (np.take(q[k], t, axis=1) for k in range(3))
    w0 = ((bx - cx) * (qy - cy) - (by - cy) * (qx - cx)) * inv[t]
    w1 = ((qx - cx) * (ay - cy) - (qy - cy) * (ax - cx)) * inv[t]
    w2 = 1.0 - w0 - w1
    ok = np.flatnonzero((w0 >= 0) & (w1 >= 0) & (w2 >= 0))
    w0, w1, w2 = w0[ok], w1[ok], w2[ok]
    z = w0 * az[ok] + w1 * bz[ok] + w2 * qz[ok]
    bary = np.stack([w0, w1], axis=1) if buf.bary is not None else None
    buf.resolve(py[row[ok]] * width + px[ok], z, ids[t[ok]], bary)


_NO_OWNER = np.iinfo(np.int64).max
PIXEL_BYTES = 8 + 8 + 3  # per pixel: depth (float64), owner (int64), image (RGB)


class _Buffers:
    """The depth buffer of a picture: per pixel the nearest candidate so far (depth, then the
    lower triangle on a tie: the order is total, so resolving block by block picks what
    resolving every candidate at once would)."""

    def __init__(self, pixels: int, smooth: bool):
        self.depth = np.full(pixels, np.inf)
        self.owner = np.full(pixels, -1, np.int64)
        self.bary = np.zeros((pixels, 2)) if smooth else None

    _kept = threading.local()

    @classmethod
    def scratch(cls, pixels: int, smooth: bool) -> _Buffers:
        """This thread's buffers of that size, cleared (made on its first call)."""
        buf = getattr(cls._kept, "buffers", None)
        if buf is None or len(buf.depth) != pixels or (buf.bary is not None) != smooth:
            buf = cls._kept.buffers = cls(pixels, smooth)
        else:
            buf.depth.fill(np.inf)
            buf.owner.fill(-1)
            if buf.bary is not None:
                buf.bary.fill(0.0)
        return buf

    def resolve(self, pix, depth, ids, bary) -> None:
        """Merge candidates (pixel, depth, triangle, barycentrics) into the buffer: per pixel the
        nearest depth wins, then the lower triangle (a NaN depth never wins, nor does an infinite
        one).  A pass per step over the candidates, no sort: the depths' minimum per pixel, the
        owners reset where it fell, then the lowest triangle at that depth."""
        before = self.depth[pix]
        np.fmin.at(self.depth, pix, depth)  # (fmin: a NaN candidate leaves the pixel as it was)
        after = self.depth[pix]
        self.owner[pix[after < before]] = _NO_OWNER  # (a candidate at the new depth takes each of them)
        at = np.flatnonzero(depth == after)  # candidates at their pixel's nearest depth so far
        np.minimum.at(self.owner, pix[at], ids[at])
        if bary is not None:
            assert self.bary is not None  # only a smooth buffer is given them, and it holds them
            won = at[ids[at] == self.owner[pix[at]]]
            self.bary[pix[won]] = bary[won]

    def image(self, colours, background) -> np.ndarray:
        """[pixels, 3] uint8: flat colours rounded per triangle, interpolated ones a block of
        pixels at a time (the colours of every pixel at once would be 24 bytes per pixel more)."""
        col = np.asarray(colours, np.float64)
        if self.bary is None:  # flat: each triangle's colour rounded once, then looked up per pixel
            lut = np.empty((len(col) + 1, 3), np.uint8)
            lut[0] = background  # (owner -1: no triangle)
            with np.errstate(invalid="ignore"):
                lut[1:] = np.clip(np.rint(col), 0, 255).astype(np.uint8)
            return np.take(lut, self.owner + 1, axis=0)
        image = np.empty((len(self.owner), 3), np.uint8)
        image[:] = background
        for s in range(0, len(self.owner), CANDIDATES):
            own = self.owner[s:s + CANDIDATES]
            at = np.flatnonzero(own >= 0)
            b = self.bary[s + at]
            c = col[own[at]]  # [P, 3 corners, 3]
            shaded = b[:, :1] * c[:, 0] + b[:, 1:2] * c[:, 1] + (1 - b[:, :1] - b[:, 1:2]) * c[:, 2]
            image[s + at] = np.clip(np.rint(shaded), 0, 255).astype(np.uint8)
        return image
