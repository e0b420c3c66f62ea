"""Read a glTF 2.0 asset from disk: the GLB or JSON container, the JSON document and its buffers.

The JSON is type-checked (:mod:`gltfbake.gltf.validate`) and turned into gltfbake's typed model
(:mod:`gltfbake.gltf.model`); the container (GLB header and chunks) and the buffer URIs are handled
here so that every length is checked before anything is allocated and so that URIs can only
name regular files inside the input's own folder.
"""
from __future__ import annotations

import base64
import binascii
import json
import os
import struct
import sys
import urllib.parse
from dataclasses import dataclass, field

from ..errors import GltfError, warn
from ..io.files import read_regular

from .model import Gltf, from_json
from .spec import CHUNK_BIN, CHUNK_JSON, GLB_MAGIC

# Extensions that do not change geometry or animation: a bake can honour them by ignoring them.
IGNORABLE_EXTENSIONS = frozenset(
    {
        "KHR_materials_emissive_strength",
        "KHR_materials_ior",
        "KHR_materials_iridescence",
        "KHR_materials_sheen",
        "KHR_materials_specular",
        "KHR_materials_transmission",
        "KHR_materials_unlit",
        "KHR_materials_variants",
        "KHR_materials_volume",
        "KHR_materials_clearcoat",
        "KHR_materials_anisotropy",
        "KHR_materials_dispersion",
        "KHR_materials_pbrSpecularGlossiness",
        "KHR_texture_transform",
        "KHR_texture_basisu",
        "EXT_texture_webp",
        "EXT_texture_avif",
        "KHR_lights_punctual",
        "KHR_xmp_json_ld",
        "KHR_xmp",
    }
)
# Extensions whose data gltfbake decodes itself.
SUPPORTED_EXTENSIONS = frozenset({"KHR_mesh_quantization", "EXT_meshopt_compression", "KHR_meshopt_compression",
                                  "KHR_draco_mesh_compression", "KHR_animation_pointer",
                                  "EXT_mesh_gpu_instancing"}) | IGNORABLE_EXTENSIONS


@dataclass
class Document:
    """A parsed asset: the typed model plus the bytes of every buffer."""

    gltf: Gltf
    buffers: list = field(default_factory=list)  # bytes per buffer index (lazily loaded)
    path: str = ""
    name: str = ""  # the file's name, as outputs record their input (its bytes are part of theirs)
    label: str = ""  # the file as messages name it: the path as the caller gave it
    files_read: list = field(default_factory=list)  # every file the bake read (for depfiles)
    glb_bin: bytes | None = None  # the GLB's binary chunk, buffer 0 when it has no uri

    def error(self, message: str, pointer: str | None = None) -> GltfError:
        return GltfError(message, pointer, self.label or self.name)

    def warn(self, message: str, pointer: str | None = None) -> None:
        warn(message, pointer, self.label or self.name)

    def referenced_files(self) -> list:
        """Real paths of every file the asset names (itself, buffer and image URIs), resolved
        without reading them: what an output must never overwrite.  URIs that cannot name a file
        here are left out (reading them fails on its own)."""
        out = [os.path.realpath(self.path)]
        for kind, items in (("buffers", self.gltf.buffers), ("images", self.gltf.images)):
            for i, item in enumerate(items):
                uri = item.uri if kind == "buffers" else item.get("uri")
                if isinstance(uri, str):
                    try:
                        full = resolve_uri(self, uri, f"/{kind}/{i}/uri")
                    except GltfError:
                        continue
                    if full is not None:
                        out.append(full)
        return out

    def buffer_checked(self, index: int, pointer: str | None = None) -> bytes:
        """The bytes of buffer ``index``, loaded on first use; ``pointer`` names the reference."""
        bufs = self.gltf.buffers or []
        if not isinstance(index, int) or not 0 <= index < len(bufs):
            raise self.error(f"buffer {index!r} does not exist ({len(bufs)} buffers)", pointer)
        data = self.buffers[index]
        if data is None:
            data = self._load_buffer(index)
            self.buffers[index] = data
        return data

    def _load_buffer(self, index: int) -> bytes:
        buf = self.gltf.buffers[index]
        ptr = f"/buffers/{index}"
        length = buf.byteLength
        if not isinstance(length, int) or length < 1:
            raise self.error(f"byteLength must be a positive integer, not {length!r}", ptr + "/byteLength")
        if buf.fallback:  # only meshopt-compressed views name it, and they read their own buffer
            raise self.error("is a meshopt fallback buffer, which holds no data to read", ptr)
        if buf.uri is None:
            data = self.glb_bin
            if index != 0 or data is None:
                raise self.error("buffer has no uri and is not the GLB binary chunk", ptr)
        else:
            data = read_uri(self, buf.uri, ptr + "/uri", max_size=length)
        if len(data) < length:
            raise self.error(f"buffer holds {len(data)} bytes, byteLength says {length}", ptr + "/byteLength")
        return data[:length] if len(data) > length + 3 else data


MAX_JSON_BYTES = 256 << 20  # a glTF's JSON larger than this is refused before it is read


def resolve_uri(doc: Document, uri, pointer: str) -> str | None:
    """The real path of the file a buffer or image URI names (None for a data: URI), refusing
    anything but a relative path that stays inside the input's own folder."""
    if not isinstance(uri, str):
        raise doc.error(f"uri must be a string, not {uri!r}", pointer)
    if uri.startswith("data:"):
        return None
    parsed = urllib.parse.urlsplit(uri)
    if parsed.scheme or parsed.netloc:
        raise doc.error(f"refusing URI with scheme {parsed.scheme or parsed.netloc!r}: only files beside the input are read", pointer)
    try:
        rel = urllib.parse.unquote(parsed.path, errors="strict") if "%" in parsed.path else parsed.path
    except UnicodeError as exc:
        raise doc.error(f"refusing {uri!r:.80}: its %-escapes are not UTF-8 ({exc})", pointer) from None
    if not rel or os.path.isabs(rel) or rel.startswith(("/", "\\")):
        raise doc.error(f"refusing absolute path {uri!r}: only files beside the input are read", pointer)
    if "\0" in rel:
        raise doc.error(f"refusing {uri!r}: it holds a NUL character", pointer)
    try:
        rel.encode(sys.getfilesystemencoding(), "strict")
        base = os.path.realpath(os.path.dirname(os.path.abspath(doc.path)))
        full = os.path.realpath(os.path.join(base, rel))
    except (UnicodeError, ValueError) as exc:
        raise doc.error(f"refusing {uri!r:.80}: not a valid file name ({exc})", pointer) from None
    if os.path.commonpath([full, base]) != base:
        raise doc.error(f"refusing {uri!r}: it resolves outside the input's folder", pointer)
    return full


def _data_uri(doc: Document, uri: str, pointer: str, max_size: int | None) -> bytes:
    head, sep, payload = uri.partition(",")
    if not sep:
        raise doc.error("data: URI has no ',' before its payload", pointer)
    if head.endswith(";base64"):
        if max_size is not None:
            payload = payload[: -(-max_size // 3) * 4]  # whole base64 quads: no more than the buffer declares
        try:
            return base64.b64decode(payload, validate=True)
        except (binascii.Error, ValueError) as exc:
            raise doc.error(f"data: URI is not valid base64 ({exc})", pointer) from None
    return urllib.parse.unquote_to_bytes(payload)


def read_uri(doc: Document, uri: str, pointer: str, max_size: int | None = None) -> bytes:
    """The bytes a buffer or image URI names: a data: URI or a regular file beside the input
    (at most ``max_size`` bytes of it are read)."""
    full = resolve_uri(doc, uri, pointer)
    if full is None:
        return _data_uri(doc, uri, pointer, max_size)
    try:
        data = read_regular(full, prefix=max_size)
    except OSError as exc:
        rel = os.path.relpath(full, os.path.dirname(os.path.realpath(doc.path)))
        raise doc.error(f"cannot read {rel!r}: {exc.strerror or exc}", pointer) from None
    doc.files_read.append(full)
    return data


def _parse_glb(data: bytes, name: str) -> tuple[str, bytes | None]:
    def err(msg):
        return GltfError(msg, None, name)

    if len(data) < 20:
        raise err(f"GLB is {len(data)} bytes, shorter than its 12-byte header and first chunk header")
    magic, version, length = struct.unpack_from("<4sII", data, 0)
    if magic != GLB_MAGIC:
        raise err("not a GLB file (bad magic)")
    if version != 2:
        raise err(f"GLB version {version} is not supported (only 2)")
    if length != len(data):
        if length > len(data):
            raise err(f"GLB header says {length} bytes, file has {len(data)}")
        # Trailing bytes after the declared length are ignored, as the spec allows readers to.
        data = data[:length]
    offset = 12
    json_text = None
    bin_chunk = None
    index = 0
    while offset < length:
        if offset + 8 > length:
            raise err(f"GLB chunk {index} header is truncated at byte {offset}")
        clen, ctype = struct.unpack_from("<II", data, offset)
        start = offset + 8
        if start + clen > length:
            raise err(f"GLB chunk {index} says {clen} bytes, only {length - start} remain")
        chunk = data[start : start + clen]
        if index == 0:
            if ctype != CHUNK_JSON:
                raise err("GLB first chunk is not JSON")
            if clen > MAX_JSON_BYTES:
                raise err(f"GLB JSON chunk is {clen} bytes, more than the {MAX_JSON_BYTES >> 20} MiB gltfbake reads")
            try:
                json_text = chunk.decode("utf-8")
            except UnicodeDecodeError as exc:
                raise err(f"GLB JSON chunk is not UTF-8 ({exc.reason} at byte {exc.start})") from None
        elif ctype == CHUNK_BIN and bin_chunk is None:
            if index != 1:
                raise err("GLB binary chunk must be the second chunk")
            bin_chunk = chunk
        # other chunk types are skipped, as the spec requires
        offset = start + ((clen + 3) & ~3)
        index += 1
    if json_text is None:
        raise err("GLB has no JSON chunk")
    return json_text, bin_chunk


def load_document(path: str | os.PathLike, name: str | None = None) -> Document:
    """Read ``path`` (.gltf or .glb) into a :class:`Document`; buffers load on first use.
    Messages name it ``name`` if given, else ``path`` as given; outputs record ``name`` or the
    path's basename."""
    path = os.fspath(path)
    label = name or path
    name = name or os.path.basename(path)
    try:
        data = read_regular(path)
    except (OSError, ValueError) as exc:
        raise GltfError(f"cannot read input: {getattr(exc, 'strerror', None) or exc}", None, label) from None
    bin_chunk = None
    if data[:4] == GLB_MAGIC:
        text, bin_chunk = _parse_glb(data, label)
    elif data[:4] == b"PK\x03\x04" or data[:8] == b"PXR-USDC":  # another of gltfbake's outputs, given back
        what = "a zip archive (an NPZ, such as gltfbake bake writes)" if data[:2] == b"PK" else "a USD crate file"
        raise GltfError(f"not glTF: {what}; this reads .gltf and .glb files (compare and preview also read NPZs)",
                        None, label)
    else:
        if len(data) > MAX_JSON_BYTES:
            raise GltfError(f"the JSON is {len(data)} bytes, more than the {MAX_JSON_BYTES >> 20} MiB gltfbake reads "
                            "(embed large buffers in a GLB or beside the .gltf, not as data: URIs)", None, label)
        try:
            text = data.decode("utf-8-sig")
        except UnicodeDecodeError as exc:
            raise GltfError(f"not a GLB and not UTF-8 JSON ({exc.reason} at byte {exc.start})", None, label) from None
    if not text.strip():
        raise GltfError("the file is empty" if not data else "the file holds only white space", None, label)
    try:
        raw = json.loads(text)
    except (ValueError, RecursionError) as exc:
        raise GltfError(f"invalid JSON: {exc}", None, label) from None
    if not isinstance(raw, dict):
        raise GltfError("the JSON document is not an object", None, label)
    _check_depth(raw, label)
    from .validate import check_schema

    check_schema(raw, label)
    gltf = from_json(raw)
    doc = Document(gltf=gltf, path=path, name=name, label=label, files_read=[os.path.abspath(path)], glb_bin=bin_chunk)
    doc.buffers = [None] * len(gltf.buffers or [])
    _check_extensions(doc)
    return doc


MAX_JSON_DEPTH = 100  # glTF's own structure is 8 deep; deeper is extras, and each reader recurses


def _check_depth(raw: dict, name: str) -> None:
    """Refuse a document nested deeper than :data:`MAX_JSON_DEPTH` (Python's JSON reader takes
    about 1000 levels; copying and writing them recurse deeper), level by level in linear time."""
    level, depth = [raw], 1
    while level:
        values = [x for v in level if type(v) is dict for x in v.values()]
        values += [x for v in level if type(v) is list for x in v]
        level, depth = [x for x in values if type(x) in (dict, list)], depth + 1
        if level and depth > MAX_JSON_DEPTH:
            raise GltfError(f"the JSON nests more than {MAX_JSON_DEPTH} levels deep", _deep_pointer(raw), name)


def _deep_pointer(raw) -> str:
    """The JSON pointer of the first container nested :data:`MAX_JSON_DEPTH` levels deep."""
    stack = [(raw, "", 1)]
    while stack:
        v, ptr, depth = stack.pop()
        if depth == MAX_JSON_DEPTH:
            return ptr
        items = v.items() if type(v) is dict else enumerate(v)
        stack.extend((x, f"{ptr}/{str(k).replace('~', '~0').replace('/', '~1')}", depth + 1)
                     for k, x in items if type(x) in (dict, list))
    return ""


def _check_extensions(doc: Document) -> None:
    required = doc.gltf.extensionsRequired
    unsupported = [e for e in required if e not in SUPPORTED_EXTENSIONS]
    if unsupported:
        raise doc.error(
            "requires extension(s) gltfbake cannot decode: " + ", ".join(map(str, unsupported)),
            "/extensionsRequired",
        )
