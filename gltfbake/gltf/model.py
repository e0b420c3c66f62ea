"""The glTF document as one typed model, the only one the bake and the writers read.

Field names are glTF's own JSON names (``node.children``, ``accessor.componentType``), so the
code reads like the specification.  Everything a bake or a writer uses is here and complete:
every attribute semantic (``JOINTS_2``, ``_CUSTOM``), morph targets, ``node.weights`` and
``mesh.weights`` (None when absent, never a default), extras.  Materials, textures, images and
samplers keep their JSON object as ``json`` as well, because writers copy them whole (their
extensions included) rather than interpret them.

It is built from JSON that :func:`gltfbake.gltf.validate.check_schema` has type-checked (wrong types
are errors there, with a pointer); references and data are checked where they are used.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass, field


def _get(d: dict, key, default=None):
    v = d.get(key, default) if isinstance(d, dict) else default
    return default if v is None else v


@dataclass
class SparsePart:
    bufferView: int | None = None
    byteOffset: int = 0
    componentType: int | None = None  # indices only


@dataclass
class Sparse:
    count: int | None
    indices: SparsePart
    values: SparsePart


@dataclass
class Accessor:
    componentType: int | None
    count: int | None
    type: str | None
    bufferView: int | None = None
    byteOffset: int = 0
    normalized: bool = False
    sparse: Sparse | None = None
    min: object = None  # as the file gives them (unchecked: only `info` reads them, and checks them)
    max: object = None

    @classmethod
    def from_json(cls, d: dict) -> "Accessor":
        sp = d.get("sparse")
        sparse = None
        if isinstance(sp, dict):
            sparse = Sparse(sp.get("count"), SparsePart(**{k: v for k, v in (sp.get("indices") or {}).items()
                                                          if k in ("bufferView", "byteOffset", "componentType")}),
                            SparsePart(**{k: v for k, v in (sp.get("values") or {}).items()
                                          if k in ("bufferView", "byteOffset")}))
        return cls(d.get("componentType"), d.get("count"), d.get("type"), d.get("bufferView"),
                   _get(d, "byteOffset", 0), bool(_get(d, "normalized", False)), sparse, d.get("min"), d.get("max"))


MESHOPT = ("KHR_meshopt_compression", "EXT_meshopt_compression")  # the same data; KHR adds a filter
DRACO = "KHR_draco_mesh_compression"
INSTANCING = "EXT_mesh_gpu_instancing"
POINTER = "KHR_animation_pointer"


def _extension(d: dict, names) -> tuple[str | None, object]:
    """(name, object) of the first of ``names`` in ``d["extensions"]``, else (None, None)."""
    ext = d.get("extensions") if isinstance(d, dict) else None
    if isinstance(ext, dict):
        for n in (names,) if isinstance(names, str) else names:
            if n in ext:
                return n, ext[n]
    return None, None


@dataclass
class BufferView:
    buffer: int | None
    byteLength: int | None
    byteOffset: int = 0
    byteStride: int | None = None
    compression: object = None  # the EXT_/KHR_meshopt_compression object: the bytes are decoded from it
    compression_name: str | None = None

    @classmethod
    def from_json(cls, d: dict) -> "BufferView":
        name, ext = _extension(d, MESHOPT)
        return cls(d.get("buffer"), d.get("byteLength"), _get(d, "byteOffset", 0), d.get("byteStride"), ext, name)


@dataclass
class Buffer:
    byteLength: int | None
    uri: str | None = None
    fallback: bool = False  # meshopt's placeholder: only compressed views name it, and it is never read

    @classmethod
    def from_json(cls, d: dict) -> "Buffer":
        _, ext = _extension(d, MESHOPT)
        return cls(d.get("byteLength"), d.get("uri"), isinstance(ext, dict) and ext.get("fallback") is True)


@dataclass
class Primitive:
    attributes: dict  # semantic -> accessor index, every semantic the file has
    indices: int | None = None
    material: int | None = None
    mode: int = 4
    targets: list = field(default_factory=list)  # [{semantic: accessor index}]
    draco: object = None  # the KHR_draco_mesh_compression object: attributes and indices decode from it

    @classmethod
    def from_json(cls, d: dict) -> "Primitive":
        return cls(dict(_get(d, "attributes", {})), d.get("indices"), d.get("material"), _get(d, "mode", 4),
                   [dict(t) for t in _get(d, "targets", [])], _extension(d, DRACO)[1])


@dataclass
class Mesh:
    primitives: list
    name: str | None = None
    weights: list | None = None  # default morph weights, None when the file has none
    extras: object = None

    @classmethod
    def from_json(cls, d: dict) -> "Mesh":
        return cls([Primitive.from_json(p) for p in _get(d, "primitives", [])], d.get("name"), d.get("weights"),
                   d.get("extras"))


@dataclass
class Node:
    name: str | None = None
    children: list = field(default_factory=list)
    mesh: int | None = None
    skin: int | None = None
    matrix: list | None = None
    translation: list | None = None
    rotation: list | None = None
    scale: list | None = None
    weights: list | None = None  # overrides mesh.weights for this instance
    instancing: object = None  # EXT_mesh_gpu_instancing: {"attributes": {TRANSLATION/ROTATION/SCALE: accessor}}

    @classmethod
    def from_json(cls, d: dict) -> "Node":
        return cls(d.get("name"), list(_get(d, "children", [])), d.get("mesh"), d.get("skin"), d.get("matrix"),
                   d.get("translation"), d.get("rotation"), d.get("scale"), d.get("weights"),
                   _extension(d, INSTANCING)[1])


@dataclass
class Skin:
    joints: list
    inverseBindMatrices: int | None = None
    name: str | None = None
    skeleton: int | None = None

    @classmethod
    def from_json(cls, d: dict) -> "Skin":
        return cls(list(_get(d, "joints", [])), d.get("inverseBindMatrices"), d.get("name"), d.get("skeleton"))


@dataclass
class AnimationSampler:
    input: int | None
    output: int | None
    interpolation: str = "LINEAR"


@dataclass
class ChannelTarget:
    node: int | None
    path: str | None
    pointer: object = None  # KHR_animation_pointer's JSON pointer, when path is "pointer"


@dataclass
class AnimationChannel:
    sampler: int | None
    target: ChannelTarget | None


@dataclass
class Animation:
    channels: list
    samplers: list
    name: str | None = None

    @classmethod
    def from_json(cls, d: dict) -> "Animation":
        channels = []
        for c in _get(d, "channels", []):
            t = c.get("target")
            target = None
            if isinstance(t, dict):
                ext = _extension(t, POINTER)[1]
                target = ChannelTarget(t.get("node"), t.get("path"), ext.get("pointer") if isinstance(ext, dict) else None)
            channels.append(AnimationChannel(c.get("sampler"), target))
        samplers = [AnimationSampler(s.get("input"), s.get("output"), _get(s, "interpolation", "LINEAR"))
                    for s in _get(d, "samplers", [])]
        return cls(channels, samplers, d.get("name"))


@dataclass
class Scene:
    nodes: list
    name: str | None = None


@dataclass
class Copied:
    """A material, texture, image or sampler: its JSON as given (what writers copy) plus the
    fields gltfbake reads.  ``json`` is ``None`` when the entry is not even an object."""

    json: dict | None

    def get(self, key, default=None):
        return self.json.get(key, default) if isinstance(self.json, dict) else default

    @property
    def name(self):
        n = self.get("name")
        return n if isinstance(n, str) else None


@dataclass
class Gltf:
    """The whole document."""

    asset: dict
    scene: int | None = None
    scenes: list = field(default_factory=list)
    nodes: list = field(default_factory=list)
    meshes: list = field(default_factory=list)
    skins: list = field(default_factory=list)
    accessors: list = field(default_factory=list)
    bufferViews: list = field(default_factory=list)
    buffers: list = field(default_factory=list)
    animations: list = field(default_factory=list)
    materials: list = field(default_factory=list)
    textures: list = field(default_factory=list)
    images: list = field(default_factory=list)
    samplers: list = field(default_factory=list)
    extensionsUsed: list = field(default_factory=list)
    extensionsRequired: list = field(default_factory=list)

    @property
    def generator(self):
        return self.asset.get("generator") if isinstance(self.asset, dict) else None


def from_json(raw: dict) -> Gltf:
    """The model of a type-checked glTF JSON document."""
    def items(key):
        v = raw.get(key)
        return v if isinstance(v, list) else []

    return Gltf(
        asset=dict(raw.get("asset") or {}),
        scene=raw.get("scene"),
        scenes=[Scene(list(_get(s, "nodes", [])), s.get("name")) for s in items("scenes")],
        nodes=[Node.from_json(n) for n in items("nodes")],
        meshes=[Mesh.from_json(m) for m in items("meshes")],
        skins=[Skin.from_json(s) for s in items("skins")],
        accessors=[Accessor.from_json(a) for a in items("accessors")],
        bufferViews=[BufferView.from_json(b) for b in items("bufferViews")],
        buffers=[Buffer.from_json(b) for b in items("buffers")],
        animations=[Animation.from_json(a) for a in items("animations")],
        materials=[Copied(copy.deepcopy(m) if isinstance(m, dict) else None) for m in items("materials")],
        textures=[Copied(copy.deepcopy(t) if isinstance(t, dict) else None) for t in items("textures")],
        images=[Copied(copy.deepcopy(i) if isinstance(i, dict) else None) for i in items("images")],
        samplers=[Copied(copy.deepcopy(s) if isinstance(s, dict) else None) for s in items("samplers")],
        extensionsUsed=list(items("extensionsUsed")),
        extensionsRequired=list(items("extensionsRequired")),
    )
