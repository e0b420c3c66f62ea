"""A small software rasteriser for preview pictures: flat-shaded triangles with a depth buffer,
vectorised over triangles and pixels (no display, no GPU, only numpy).

Orthographic views (``front`` looks down -Z, ``side`` down -X, ``top`` down -Y, glTF's +Y up),
pixel centres at half-integers; a pixel belongs to a triangle when its centre is inside or on an
edge; the nearest triangle at a pixel wins (a real depth test, so a back triangle never covers a
front one).  Triangles are rasterised in blocks grouped by the size of their screen bounding box,
so a mesh of many small triangles costs a few candidate pixels each.
"""
from __future__ import annotations

import numpy as np

VIEWS = {  # (right, up, towards the viewer) axes of each view, in glTF's Y-up world
    "front": (np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), np.array([0, 0, 1.0])),
    "side": (np.array([0, 0, -1.0]), np.array([0, 1.0, 0]), np.array([1.0, 0, 0])),
    "top": (np.array([1.0, 0, 0]), np.array([0, 0, -1.0]), np.array([0, 1.0, 0])),
}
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
              background=(255, 255, 255)) -> tuple[np.ndarray, np.ndarray]:
    """(image [height, width, 3] uint8, triangle index per pixel [height, width], -1 where none)
    of triangles [T, 3] over ``screen`` points [V, 3] (from :meth:`Camera.project`), nearest
    first, each filled with its colour ``colours`` [T, 3] (0-255), or, given per-corner colours
    [T, 3 corners, 3], with those interpolated across it (barycentric, as a GPU interpolates a
    varying in an orthographic view).

    Memory: :data:`PIXEL_BYTES` per pixel (the depth buffer, the owners, the image; twice that
    for per-corner colours) and the candidates of one block (:data:`CANDIDATES`), whatever the
    mesh's depth complexity: every block is resolved into the depth buffer at once."""
    tri = np.asarray(triangles, np.int64)
    p = screen[tri]  # [T, 3 corners, 3]
    x0 = np.clip(np.ceil(p[:, :, 0].min(1) - 0.5), 0, width - 1).astype(np.int64)
    x1 = np.clip(np.floor(p[:, :, 0].max(1) - 0.5), -1, width - 1).astype(np.int64)
    y0 = np.clip(np.ceil(p[:, :, 1].min(1) - 0.5), 0, height - 1).astype(np.int64)
    y1 = np.clip(np.floor(p[:, :, 1].max(1) - 0.5), -1, height - 1).astype(np.int64)
    area = ((p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1]) - (p[:, 1, 1] - p[:, 0, 1]) * (p[:, 2, 0] - p[:, 0, 0]))
    live = (x1 >= x0) & (y1 >= y0) & (area != 0) & np.all(np.isfinite(p.reshape(len(p), -1)), axis=1)
    span = np.maximum(x1 - x0 + 1, y1 - y0 + 1)
    smooth = np.ndim(colours) == 3
    buf = _Buffers(width * height, smooth)
    size = 1
    while True:
        group = np.flatnonzero(live & (span <= size) & (span > size // 2))
        if len(group):
            per = max(1, CANDIDATES // (size * size))
            oy, ox = np.divmod(np.arange(size * size), size)
            for s in range(0, len(group), per):
                g = group[s:s + per]
                px = x0[g][:, None] + ox[None, :]
                py = y0[g][:, None] + oy[None, :]
                ok = (px <= x1[g][:, None]) & (py <= y1[g][:, None])
                cx, cy = px + 0.5, py + 0.5
                q = p[g]
                inv = 1.0 / area[g][:, None]
                # barycentric weights from the edge functions, positive inside for either winding
                w0 = ((q[:, 1, 0:1] - cx) * (q[:, 2, 1:2] - cy) - (q[:, 1, 1:2] - cy) * (q[:, 2, 0:1] - cx)) * inv
                w1 = ((q[:, 2, 0:1] - cx) * (q[:, 0, 1:2] - cy) - (q[:, 2, 1:2] - cy) * (q[:, 0, 0:1] - cx)) * inv
                w2 = 1.0 - w0 - w1
                ok &= (w0 >= 0) & (w1 >= 0) & (w2 >= 0)
                z = w0 * q[:, 0, 2:3] + w1 * q[:, 1, 2:3] + w2 * q[:, 2, 2:3]
                rows, cols = np.nonzero(ok)
                bary = np.stack([w0[rows, cols], w1[rows, cols]], axis=1) if smooth else None
                buf.resolve(py[rows, cols] * width + px[rows, cols], z[rows, cols], g[rows], bary)
        if size >= max(width, height) or not np.any(live & (span > size)):
            break
        size *= 2
    return buf.image(colours, background).reshape(height, width, 3), buf.owner.reshape(height, width)


PIXEL_BYTES = 8 + 8 + 3  # per pixel: depth (float64), owner (int64), image (RGB)


class _Buffers:
    """The depth buffer of a picture: per pixel the nearest candidate so far (depth, then the
    lower triangle on a tie: the order is total, so resolving block by block picks what
    resolving every candidate at once would)."""

    def __init__(self, pixels: int, smooth: bool):
        self.depth = np.full(pixels, np.inf)
        self.owner = np.full(pixels, -1, np.int64)
        self.bary = np.zeros((pixels, 2)) if smooth else None

    def resolve(self, pix, depth, ids, bary) -> None:
        order = np.lexsort((ids, depth, pix))  # per pixel, nearest first (ties: the lower triangle)
        pix, depth, ids = pix[order], depth[order], ids[order]
        first = np.ones(len(pix), bool)
        first[1:] = pix[1:] != pix[:-1]
        pix, depth, ids = pix[first], depth[first], ids[first]
        old_d, old_id = self.depth[pix], self.owner[pix]
        win = (depth < old_d) | ((depth == old_d) & (ids < old_id))
        pix = pix[win]
        self.depth[pix], self.owner[pix] = depth[win], ids[win]
        if bary is not None:
            assert self.bary is not None  # only a smooth buffer is given them, and it holds them
            self.bary[pix] = bary[order][first][win]

    def image(self, colours, background) -> np.ndarray:
        """[pixels, 3] uint8, coloured a block of pixels at a time (the colours of every pixel
        at once would be 24 bytes per pixel more)."""
        image = np.empty((len(self.owner), 3), np.uint8)
        image[:] = background
        col = np.asarray(colours, np.float64)
        for s in range(0, len(self.owner), CANDIDATES):
            own = self.owner[s:s + CANDIDATES]
            at = np.flatnonzero(own >= 0)
            if self.bary is None:
                shaded = col[own[at]]
            else:
                b = self.bary[s + at]
                c = col[own[at]]  # [P, 3 corners, 3]
                shaded = b[:, :1] * c[:, 0] + b[:, 1:2] * c[:, 1] + (1 - b[:, :1] - b[:, 1:2]) * c[:, 2]
            image[s + at] = np.clip(np.rint(shaded), 0, 255).astype(np.uint8)
        return image
