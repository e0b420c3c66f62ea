"""A loaded asset: the document plus its decoded accessors, hierarchy, clips and primitives.

``gltfbake.load(path)`` returns an :class:`Asset`, which :func:`gltfbake.bake` bakes.  Everything
is read lazily and cached, so ``info`` on a large file reads no vertex data.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..gltf.accessors import Accessors
from ..gltf.source import Input
from ..defaults import FIRST_CLIP, clip_index
from ..errors import ParameterError


MAX_INSTANCES = 100_000  # GPU instances baked one by one (each a primitive of its own), at most, in all


@dataclass(frozen=True)
class Instance:
    """One mesh at one node of the scene: what a bake writes as ``node{N}_mesh{M}_prim{P}``;
    with EXT_mesh_gpu_instancing, one of the node's instances, ``node{N}_mesh{M}_prim{P}_inst{I}``."""

    node: int
    mesh: int
    instance: int | None = None


class Asset:
    def __init__(self, doc):
        self.doc = doc
        self.accessors = Accessors(doc)
        self._geometry: dict = {}
        self._clips: dict = {}
        self._skins: dict = {}
        self._instances: dict = {}
        self.input = Input(doc, self.accessors)  # what writers read of the file

    # -- the document -------------------------------------------------------------------------

    @property
    def name(self) -> str:
        return self.doc.name

    @property
    def gltf(self):
        return self.doc.gltf

    @cached_property
    def hierarchy(self):
        from ..evaluate.scene import read_hierarchy

        return read_hierarchy(self.doc)

    @property
    def animation_names(self) -> list:
        return [a.name for a in (self.gltf.animations or [])]

    def clip(self, animation=FIRST_CLIP):
        """The clip for an index, a name, :data:`~gltfbake.defaults.FIRST_CLIP`, or
        ``None``/``"none"`` (no animation: ``None``)."""
        from ..evaluate.animation import read_clip

        index = self.animation_index(animation)
        if index is None:
            return None
        if index not in self._clips:
            self._clips[index] = read_clip(self.doc, self.accessors, index)
        return self._clips[index]

    def animation_index(self, animation) -> int | None:
        """The index of the clip ``animation`` names, or None for the rest pose: the one place
        the default clip is decided (:data:`~gltfbake.defaults.FIRST_CLIP`: the first clip, or
        the rest pose when the asset has none; ``None``/``"none"``: the rest pose)."""
        anims = self.gltf.animations or []
        if animation is FIRST_CLIP:
            return 0 if anims else None
        if animation is None or (isinstance(animation, str) and animation.lower() == "none"):
            return None
        if isinstance(animation, (int, np.integer)) and not isinstance(animation, bool):
            if not 0 <= animation < len(anims):
                raise self._misfit("animation", f"animation {animation} does not exist; {self._clip_list()}")
            return int(animation)
        names = [a.name for a in anims]
        if animation in names:
            return names.index(animation)
        index = clip_index(animation) if isinstance(animation, str) else None
        if index is not None:
            if index < len(anims):
                return index
            raise self._misfit("animation", f"animation {animation} does not exist; {self._clip_list()}")
        raise self._misfit("animation", f"no animation named {animation!r}; {self._clip_list()}")

    def _misfit(self, parameter: str, text: str):
        """An option that does not fit this asset (a usage error, not a fault of the file)."""
        return ParameterError("{file}: {text}", parameter, file=self.doc.label or self.doc.name, text=text)

    def _clip_list(self) -> str:
        anims = self.gltf.animations or []
        if not anims:
            return "the asset has no animations"
        return "available: " + ", ".join(f"{i} ({a.name!r})" if a.name else str(i) for i, a in enumerate(anims))

    def scene_roots(self, scene: int | None = None) -> list:
        """Root nodes of scene ``scene``, by default the file's (``scene``, else scene 0, else
        every parentless node)."""
        g = self.gltf
        scenes = g.scenes or []
        if scene is not None and not (isinstance(scene, int) and 0 <= scene < len(scenes)):
            raise self._misfit("scene", f"scene {scene!r} does not exist ({len(scenes)} scene{'s' * (len(scenes) != 1)}"
                                        f"{': ' + self._scene_list() if scenes else ''})")
        if scenes:
            si = scene if scene is not None else g.scene if g.scene is not None else 0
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

    def _scene_list(self) -> str:
        return ", ".join(f"{i} ({s.name!r})" if s.name else str(i) for i, s in enumerate(self.gltf.scenes))

    def instances(self, scene: int | None = None, gpu_instances: bool = True) -> list:
        """Every (node, mesh) in the scene (default: the file's), in node order; a node with
        EXT_mesh_gpu_instancing gives one per instance (``gpu_instances=False``: one, without
        them)."""
        g = self.gltf
        nodes = g.nodes or []
        meshes = g.meshes or []
        stack = list(self.scene_roots(scene))
        found = set()
        while stack:
            n = stack.pop()
            if n in found:
                continue
            found.add(n)
            stack.extend(nodes[n].children or [])
        out: list[Instance] = []
        copies = 0
        for n in sorted(found):
            m = nodes[n].mesh
            if m is None:
                continue
            if not isinstance(m, int) or not 0 <= m < len(meshes):
                raise self.doc.error(f"mesh {m!r} does not exist ({len(meshes)} meshes)", f"/nodes/{n}/mesh")
            if gpu_instances and nodes[n].instancing is not None:
                copies += self.declared_instances(n)
                if copies > MAX_INSTANCES:  # counted before any is decoded: nodes may share one accessor
                    raise self.doc.error(f"the scene's nodes have {copies} GPU instances up to here; gltfbake "
                                         f"bakes at most {MAX_INSTANCES} (--no-instances bakes each node once)",
                                         f"/nodes/{n}/extensions/EXT_mesh_gpu_instancing")
                if nodes[n].skin is not None:
                    self.doc.warn("a skinned mesh with GPU instances: baked once, without them (where the "
                                  "instances go relative to the skeleton is not defined)",
                                  f"/nodes/{n}/extensions/EXT_mesh_gpu_instancing")
                else:
                    out.extend(Instance(n, m, i) for i in range(len(self.instance_matrices(n))))
                    continue
            out.append(Instance(n, m))
        return out

    def declared_instances(self, node: int) -> int:
        """How many copies of its mesh ``node`` bakes as: its GPU instances (the count its
        EXT_mesh_gpu_instancing accessors declare, nothing decoded), 1 without them or when
        skinned.  What is malformed is left for :meth:`instance_matrices` to name."""
        nd = self.gltf.nodes[node]
        attrs = nd.instancing.get("attributes") if isinstance(nd.instancing, dict) else None
        if nd.instancing is None or nd.skin is not None or not isinstance(attrs, dict):
            return 1
        ptr = f"/nodes/{node}/extensions/EXT_mesh_gpu_instancing/attributes"
        counts = [self.accessors.meta(attrs[sem], f"{ptr}/{sem}").count
                  for sem in ("TRANSLATION", "ROTATION", "SCALE") if sem in attrs]
        return max(counts, default=1)

    def instance_matrices(self, node: int) -> np.ndarray:
        """[I, 4, 4] float64: the instance transforms of EXT_mesh_gpu_instancing on ``node``
        (TRANSLATION, ROTATION, SCALE attributes; each defaults to identity), relative to it."""
        if node in self._instances:
            return self._instances[node]
        from ..evaluate.transforms import compose_trs

        ptr = f"/nodes/{node}/extensions/EXT_mesh_gpu_instancing"
        ext = self.gltf.nodes[node].instancing
        attrs = ext.get("attributes") if isinstance(ext, dict) else None
        if not isinstance(attrs, dict) or not attrs:
            raise self.doc.error("needs an attributes object naming TRANSLATION, ROTATION or SCALE", ptr)
        parts, count = {}, None
        for sem, width in (("TRANSLATION", 3), ("ROTATION", 4), ("SCALE", 3)):
            if sem not in attrs:
                continue
            aptr = f"{ptr}/attributes/{sem}"
            declared = self.accessors.meta(attrs[sem], aptr).count
            if declared > MAX_INSTANCES:  # each instance is a whole copy of the mesh in the output
                raise self.doc.error(f"{declared} instances; gltfbake bakes at most {MAX_INSTANCES} per node "
                                     "(--no-instances bakes the node once)", aptr)
            v = self.accessors.floats(attrs[sem], aptr)
            if v.shape[1] != width:
                raise self.doc.error(f"{sem} must be {'VEC4' if width == 4 else 'VEC3'}", aptr)
            if not np.all(np.isfinite(v)):
                raise self.doc.error(f"{sem} has non-finite values", aptr)
            if count is not None and len(v) != count:
                raise self.doc.error(f"{sem} has {len(v)} instances, the others {count}", aptr)
            count = len(v)
            parts[sem] = v
        if count is None:
            raise self.doc.error("names none of TRANSLATION, ROTATION, SCALE", ptr + "/attributes")
        r = parts.get("ROTATION", np.tile([0.0, 0.0, 0.0, 1.0], (count, 1)))
        norms = np.linalg.norm(r, axis=1)
        if np.any(norms < 1e-6):
            raise self.doc.error(f"instance {int(np.argmax(norms < 1e-6))} has a zero quaternion",
                                 ptr + "/attributes/ROTATION")
        m = compose_trs(parts.get("TRANSLATION", np.zeros((count, 3))), r / norms[:, None],
                        parts.get("SCALE", np.ones((count, 3))))
        self._instances[node] = m
        return m

    def geometry(self, mesh: int, primitive: int):
        from ..skin.primitives import read_geometry

        key = (mesh, primitive)
        if key not in self._geometry:
            self._geometry[key] = read_geometry(self.doc, self.accessors, mesh, primitive)
        return self._geometry[key]

    def skin_inputs(self, skin: int, inst: Instance, primitive: int):
        """(joint nodes, inverse binds, joint slots, weights) of a skinned primitive, checked and
        normalised once per asset (so several bakes of it warn once)."""
        from ..skin.skinning import skin_inputs

        key = (skin, inst.mesh, primitive)
        if key not in self._skins:
            self._skins[key] = skin_inputs(self.doc, self.accessors, skin, self.geometry(inst.mesh, primitive),
                                           inst.node, f"/meshes/{inst.mesh}/primitives/{primitive}")
        return self._skins[key]
