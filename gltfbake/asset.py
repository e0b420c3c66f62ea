"""A loaded asset: the document plus its decoded accessors, hierarchy, clips and primitives.

``gltfbake.load(path)`` returns an :class:`Asset` (one that can bake itself, see
:class:`gltfbake.bake.BakeableAsset`).  Everything is read lazily and cached, so ``info`` on a large file reads
no vertex data.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .accessors import Accessors
from .document import load_document


@dataclass(frozen=True)
class Instance:
    """One mesh at one node of the scene: what a bake writes as ``node{N}_mesh{M}_prim{P}``."""

    node: int
    mesh: int


class Asset:
    def __init__(self, doc):
        self.doc = doc
        self.accessors = Accessors(doc)
        self._geometry: dict = {}
        self._clips: dict = {}
        self._skins: dict = {}

    # -- the document -------------------------------------------------------------------------

    @property
    def name(self) -> str:
        return self.doc.name

    @property
    def gltf(self):
        return self.doc.gltf

    @cached_property
    def hierarchy(self):
        from .scene import read_hierarchy

        return read_hierarchy(self.doc)

    @property
    def animation_names(self) -> list:
        return [a.name for a in (self.gltf.animations or [])]

    def clip(self, animation=0):
        """The clip for an index, a name, or ``None``/``"none"`` (no animation: ``None``)."""
        from .animation import read_clip

        index = self.animation_index(animation)
        if index is None:
            return None
        if index not in self._clips:
            self._clips[index] = read_clip(self.doc, self.accessors, index)
        return self._clips[index]

    def animation_index(self, animation) -> int | None:
        anims = self.gltf.animations or []
        if animation is None or (isinstance(animation, str) and animation.lower() == "none"):
            return None
        if isinstance(animation, (int, np.integer)) and not isinstance(animation, bool):
            if not 0 <= animation < len(anims):
                raise self.doc.error(f"animation {animation} does not exist; {self._clip_list()}")
            return int(animation)
        names = [a.name for a in anims]
        if animation in names:
            return names.index(animation)
        if isinstance(animation, str) and animation.isdigit() and int(animation) < len(anims):
            return int(animation)
        raise self.doc.error(f"no animation named {animation!r}; {self._clip_list()}")

    def _clip_list(self) -> str:
        anims = self.gltf.animations or []
        if not anims:
            return "the asset has no animations"
        return "available: " + ", ".join(f"{i} ({a.name!r})" if a.name else str(i) for i, a in enumerate(anims))

    def scene_roots(self) -> list:
        """Root nodes of the default scene (``scene``, else scene 0, else every parentless node)."""
        g = self.gltf
        scenes = g.scenes or []
        if scenes:
            si = g.scene if g.scene is not None else 0
            if not 0 <= si < len(scenes):
                raise self.doc.error(f"scene {si} does not exist ({len(scenes)} scenes)", "/scene")
            roots = scenes[si].nodes or []
            n = len(g.nodes or [])
            for j, r in enumerate(roots):
                if not isinstance(r, int) or not 0 <= r < n:
                    raise self.doc.error(f"node {r!r} does not exist ({n} nodes)", f"/scenes/{si}/nodes/{j}")
            parents = self.hierarchy.parents
            for j, r in enumerate(roots):
                if parents[r] >= 0:
                    raise self.doc.error(f"node {r} is a scene root but has parent {parents[r]}", f"/scenes/{si}/nodes/{j}")
            return list(roots)
        return [int(i) for i in np.flatnonzero(self.hierarchy.parents < 0)]

    def instances(self) -> list:
        """Every (node, mesh) in the default scene, in node order."""
        g = self.gltf
        nodes = g.nodes or []
        meshes = g.meshes or []
        stack = list(self.scene_roots())
        found = set()
        while stack:
            n = stack.pop()
            if n in found:
                continue
            found.add(n)
            stack.extend(nodes[n].children or [])
        out = []
        for n in sorted(found):
            m = nodes[n].mesh
            if m is None:
                continue
            if not isinstance(m, int) or not 0 <= m < len(meshes):
                raise self.doc.error(f"mesh {m!r} does not exist ({len(meshes)} meshes)", f"/nodes/{n}/mesh")
            out.append(Instance(n, m))
        return out

    def geometry(self, mesh: int, primitive: int):
        from .primitives import read_geometry

        key = (mesh, primitive)
        if key not in self._geometry:
            self._geometry[key] = read_geometry(self.doc, self.accessors, mesh, primitive)
        return self._geometry[key]

    def skin_inputs(self, skin: int, inst: Instance, primitive: int):
        """(joint nodes, inverse binds, joint slots, weights) of a skinned primitive, checked and
        normalised once per asset (so several bakes of it warn once)."""
        from .skinning import skin_inputs

        key = (skin, inst.mesh, primitive)
        if key not in self._skins:
            self._skins[key] = skin_inputs(self.doc, self.accessors, skin, self.geometry(inst.mesh, primitive),
                                           inst.node, f"/meshes/{inst.mesh}/primitives/{primitive}")
        return self._skins[key]


def load(path: str | os.PathLike, name: str | None = None) -> Asset:
    """Read a .gltf or .glb file.  Raises :class:`gltfbake.GltfError` on invalid input."""
    return Asset(load_document(path, name))
