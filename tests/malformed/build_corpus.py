#!/usr/bin/env python3
"""Rebuild the malformed-input corpus in this folder: ``python tests/malformed/build_corpus.py``.

Each case is a small asset broken in one way, derived from the bundled arm sample, and an entry
in ``expected.json``: the exit status ``gltfbake bake`` must give, the JSON pointer its one-line
message must name (null where the file as a whole is at fault), and a word the message must
contain.  ``tests/test_malformed.py`` runs them all.
"""
import json
import os
import struct
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(os.path.dirname(HERE)))

import numpy as np  # noqa: E402

from gltfbake.gltf.builder import ARRAY_BUFFER  # noqa: E402
from gltfbake.samples import arm2d  # noqa: E402

CASES = {}


def case(name, pointer, word, code=1, ext="gltf"):
    def deco(fn):
        CASES[name] = (fn, pointer, word, code, ext)
        return fn
    return deco


def base():
    return arm2d(segments=2)


def acc_of(b, attr):
    return b.gltf["meshes"][0]["primitives"][0]["attributes"][attr]


# -- references ----------------------------------------------------------------------------------
@case("skin_joint_unresolved", "/skins/0/joints/1", "does not exist")
def _(b):
    b.gltf["skins"][0]["joints"][1] = 99


@case("skin_ibm_too_few", "/skins/0/inverseBindMatrices", "has 2 matrices, skin has 3 joints")
def _(b):
    b.gltf["accessors"][b.gltf["skins"][0]["inverseBindMatrices"]]["count"] = 2


@case("skin_ibm_wrong_type", "/skins/0/inverseBindMatrices", "MAT4")
def _(b):
    a = b.gltf["accessors"][b.gltf["skins"][0]["inverseBindMatrices"]]
    a["type"], a["count"] = "VEC4", 12


@case("skin_no_joints", "/skins/0/joints", "no joints")
def _(b):
    b.gltf["skins"][0]["joints"] = []


@case("skin_joint_twice", "/skins/0/joints", "twice")
def _(b):
    b.gltf["skins"][0]["joints"][2] = b.gltf["skins"][0]["joints"][1]


@case("node_mesh_unresolved", "/nodes/3/mesh", "does not exist")
def _(b):
    b.gltf["nodes"][3]["mesh"] = 5


@case("node_skin_unresolved", "/nodes/3/skin", "does not exist")
def _(b):
    b.gltf["nodes"][3]["skin"] = 5


@case("node_child_unresolved", "/nodes/1/children/0", "does not exist")
def _(b):
    b.gltf["nodes"][1]["children"] = [40]


@case("node_cycle", "/nodes/1/children", "cycle")
def _(b):
    b.gltf["nodes"][2]["children"] = [1]
    b.gltf["nodes"][0]["children"] = []


@case("node_two_parents", "/nodes/3/children/0", "only one")
def _(b):
    b.gltf["nodes"][3]["children"] = [2]


@case("scene_node_unresolved", "/scenes/0/nodes/0", "does not exist")
def _(b):
    b.gltf["scenes"][0]["nodes"][0] = 77


@case("channel_node_unresolved", "/animations/0/channels/0/target/node", "does not exist")
def _(b):
    b.gltf["animations"][0]["channels"][0]["target"]["node"] = 42


@case("channel_sampler_unresolved", "/animations/0/channels/1/sampler", "does not exist")
def _(b):
    b.gltf["animations"][0]["channels"][1]["sampler"] = 9


@case("attribute_accessor_unresolved", "/meshes/0/primitives/0/attributes/NORMAL", "does not exist")
def _(b):
    b.gltf["meshes"][0]["primitives"][0]["attributes"]["NORMAL"] = 300


@case("accessor_view_unresolved", "/accessors/0/bufferView", "does not exist")
def _(b):
    b.gltf["accessors"][0]["bufferView"] = 99


# -- accessor data -------------------------------------------------------------------------------
@case("accessor_past_view", "/accessors/5/count", "need")
def _(b):
    b.gltf["accessors"][b.gltf["skins"][0]["inverseBindMatrices"]]["count"] = 1000


@case("view_past_buffer", "/bufferViews/0/byteLength", "outside buffer")
def _(b):
    b.gltf["bufferViews"][0]["byteLength"] = 10**6


@case("view_bad_stride", "/bufferViews/0/byteStride", "byteStride")
def _(b):
    b.gltf["bufferViews"][0]["byteStride"] = 6


@case("accessor_count_absurd", "/accessors/5/count", "too large")
def _(b):
    a = b.gltf["accessors"][b.gltf["skins"][0]["inverseBindMatrices"]]
    a.pop("bufferView")
    a["count"] = 10**12
    a["sparse"] = {"count": 1, "indices": {"bufferView": 0, "componentType": 5125}, "values": {"bufferView": 0}}


@case("accessor_count_string", "/accessors/0/count", "integer")
def _(b):
    b.gltf["accessors"][0]["count"] = "nine"


@case("accessor_misaligned", "/accessors/0/byteOffset", "multiple")
def _(b):
    b.gltf["accessors"][0]["byteOffset"] = 2


@case("index_out_of_range", "/accessors/14", "not below the vertex count")
def _(b):
    tri = np.zeros(6, np.uint16)
    tri[4] = 200
    b.gltf["meshes"][0]["primitives"][0]["indices"] = b.accessor(tri, minmax=False)  # accessor 14


@case("sparse_not_increasing", "/accessors/0/sparse/indices", "strictly increase")
def _(b):
    idx = b.view(np.array([3, 1], "<u4").tobytes())
    vals = b.view(np.zeros((2, 3), "<f4").tobytes())
    b.gltf["accessors"][0]["sparse"] = {"count": 2, "indices": {"bufferView": idx, "componentType": 5125},
                                        "values": {"bufferView": vals}}


@case("position_vec2", "/meshes/0/primitives/0/attributes/POSITION", "VEC3")
def _(b):
    a = b.gltf["accessors"][0]
    a["type"] = "VEC2"


@case("joints_float", "/meshes/0/primitives/0/attributes/JOINTS_0", "cannot use componentType FLOAT")
def _(b):
    b.gltf["accessors"][acc_of(b, "JOINTS_0")]["componentType"] = 5126


@case("joint_index_past_skin", "/meshes/0/primitives/0/attributes/JOINTS_0", "skin 0 has 2 joints")
def _(b):
    b.gltf["skins"][0]["joints"] = b.gltf["skins"][0]["joints"][:2]
    ibm = b.gltf["accessors"][b.gltf["skins"][0]["inverseBindMatrices"]]
    ibm["count"] = 2
    b._expect_joints = 2


@case("attribute_count_mismatch", "/meshes/0/primitives/0/attributes/NORMAL", "elements, POSITION has")
def _(b):
    b.gltf["accessors"][acc_of(b, "NORMAL")]["count"] = 4


@case("morph_weights_count", "/meshes/0/weights", "default weights")
def _(b):
    t = b.accessor(np.zeros((9, 3)), target=ARRAY_BUFFER)
    b.gltf["meshes"][0]["primitives"][0]["targets"] = [{"POSITION": t}]
    b.gltf["meshes"][0]["weights"] = [0.5, 0.5]


# -- animation data ------------------------------------------------------------------------------
def _input(b, ch=0):
    return b.gltf["accessors"][b.gltf["animations"][0]["samplers"][ch]["input"]]


@case("sampler_times_nan", "/animations/0/samplers/0/input", "non-finite")
def _(b):
    b._times = [0.0, float("nan"), 1.0]


@case("sampler_times_negative", "/animations/0/samplers/0/input", "negative")
def _(b):
    b._times = [-1.0, 0.4, 1.0]


@case("sampler_input_not_float", "/animations/0/samplers/0/input", "must be SCALAR float, is SCALAR of UNSIGNED_INT")
def _(b):
    _input(b)["componentType"] = 5125


@case("sampler_output_count", "/animations/0/samplers/0/output", "not a multiple of 3 keys")
def _(b):
    b.gltf["accessors"][b.gltf["animations"][0]["samplers"][0]["output"]]["count"] = 2


@case("sampler_interpolation_unknown", "/animations/0/samplers/0/interpolation", "unknown interpolation")
def _(b):
    b.gltf["animations"][0]["samplers"][0]["interpolation"] = "BEZIER"


@case("cubic_single_key", "/animations/0/samplers/0/input", "at least 2 keys")
def _(b):
    s = b.gltf["animations"][0]["samplers"][0]
    s["interpolation"] = "CUBICSPLINE"
    s["input"] = b.accessor(np.array([0.0], np.float32), minmax=True)
    s["output"] = b.accessor(np.zeros((3, 4), np.float32))


@case("rotation_zero_quaternion", "/animations/0/samplers/0/output", "zero quaternion")
def _(b):
    s = b.gltf["animations"][0]["samplers"][0]
    s["output"] = b.accessor(np.array([[0, 0, 0, 1], [0, 0, 0, 0], [0, 0, 0, 1]], np.float32))


@case("path_unknown", "/animations/0/channels/0/target/path", "unknown target path")
def _(b):
    b.gltf["animations"][0]["channels"][0]["target"]["path"] = "position"


@case("channel_duplicate", "/animations/0/channels/1/target", "already animates")
def _(b):
    b.gltf["animations"][0]["channels"][1]["target"] = dict(b.gltf["animations"][0]["channels"][0]["target"])


@case("transform_overflow", None, "not finite")
def _(b):
    b.gltf["nodes"][0]["scale"] = [1e39, 1e39, 1e39]  # finite in JSON, not in float32


@case("node_translation_nan", "/nodes/1/translation", "finite")
def _(b):
    b._nan_translation = True


# -- containers, buffers, URIs ---------------------------------------------------------------------
for _name, _uri, _word in [
    ("uri_escapes_folder", "../outside.bin", "outside the input's folder"),
    ("uri_absolute", "/etc/passwd", "absolute path"),
    ("uri_network", "https://example.com/arm.bin", "scheme"),
    ("uri_bad_base64", "data:application/octet-stream;base64,AAAA$$$$", "base64"),
    ("uri_missing_file", "missing.bin", "cannot read"),
]:
    case(_name, "/buffers/0/uri", _word)(lambda b, uri=_uri: setattr(b, "_uri", uri))


@case("buffer_longer_than_data", "/buffers/0/byteLength", "byteLength says")
def _(b):
    b._byte_length = 10**7


@case("required_unknown", "/extensionsRequired", "EXT_unknown_geometry")
def _(b):
    b.gltf["extensionsUsed"] = b.gltf["extensionsRequired"] = ["EXT_unknown_geometry"]


# -- compressed data (the decoders: DracoPy, meshoptimizer; tests extras) -------------------------
MESHOPT_PTR = "/bufferViews/0/extensions/EXT_meshopt_compression"  # POSITION's view in the arm


def _meshopt(b, **fields):
    view = b.gltf["bufferViews"][b.gltf["accessors"][acc_of(b, "POSITION")]["bufferView"]]
    ext = {"buffer": 0, "byteOffset": view["byteOffset"], "byteLength": view["byteLength"], "byteStride": 12,
           "count": view["byteLength"] // 12, "mode": "ATTRIBUTES", **fields}
    view["extensions"] = {"EXT_meshopt_compression": ext}
    b.gltf["extensionsUsed"] = b.gltf["extensionsRequired"] = ["EXT_meshopt_compression"]


@case("meshopt_corrupt_stream", MESHOPT_PTR, "corrupt")
def _(b):
    _meshopt(b)  # the view's own float bytes: not an encoded stream (no 0xa0 header)


@case("meshopt_bad_mode", MESHOPT_PTR, "mode")
def _(b):
    _meshopt(b, mode="WIGGLE")


@case("meshopt_size_mismatch", MESHOPT_PTR, "byteLength")
def _(b):
    _meshopt(b, count=2)


@case("meshopt_filter_on_indices", MESHOPT_PTR, "ATTRIBUTES only")
def _(b):
    _meshopt(b, mode="INDICES", byteStride=4, count=27, filter="OCTAHEDRAL")


@case("draco_garbage", "/meshes/0/primitives/0/extensions/KHR_draco_mesh_compression", "cannot be decoded")
def _(b):
    prim = b.gltf["meshes"][0]["primitives"][0]
    view = b.gltf["accessors"][prim["attributes"]["POSITION"]]["bufferView"]
    prim["extensions"] = {"KHR_draco_mesh_compression": {"bufferView": view, "attributes": {"POSITION": 0}}}
    b.gltf["extensionsUsed"] = b.gltf["extensionsRequired"] = ["KHR_draco_mesh_compression"]


@case("asset_missing", "/asset", "asset")
def _(b):
    b._no_asset = True


@case("version_1", "/asset/version", "version")
def _(b):
    b.gltf["asset"]["version"] = "1.0"


@case("nothing_to_bake", None, "nothing to bake")
def _(b):
    for n in b.gltf["nodes"]:
        n.pop("mesh", None)


@case("lines_only", None, "nothing to bake")
def _(b):
    b.gltf["meshes"][0]["primitives"][0]["mode"] = 1


@case("glb_length_too_long", None, "GLB header says", ext="glb")
def _(b):
    b._glb = "length"


@case("glb_chunk_past_end", None, "GLB chunk 1", ext="glb")
def _(b):
    b._glb = "chunk"


@case("glb_bad_version", None, "GLB version", ext="glb")
def _(b):
    b._glb = "version"


@case("not_json", None, "invalid JSON")
def _(b):
    b._raw_text = "{ this is not json"


def build(name):
    fn, pointer, word, code, ext = CASES[name]
    b = base()
    fn(b)
    if getattr(b, "_times", None) is not None:
        s = b.gltf["animations"][0]["samplers"][0]
        s["input"] = b.accessor(np.array(b._times, np.float32), minmax=False)
    path = os.path.join(HERE, f"{name}.{ext}")
    if ext == "glb":
        data = bytearray(b.glb_bytes())
        if b._glb == "length":
            struct.pack_into("<I", data, 8, len(data) + 100)
        elif b._glb == "chunk":
            jlen = struct.unpack_from("<I", data, 12)[0]
            struct.pack_into("<I", data, 20 + jlen, 10**6)
        elif b._glb == "version":
            struct.pack_into("<I", data, 4, 1)
        open(path, "wb").write(bytes(data))
        return path
    doc = b.document("data:application/octet-stream;base64,")
    import base64

    doc["buffers"][0]["uri"] = getattr(b, "_uri", None) or (
        "data:application/octet-stream;base64," + base64.b64encode(bytes(b.binary)).decode())
    if getattr(b, "_byte_length", None):
        doc["buffers"][0]["byteLength"] = b._byte_length
    if getattr(b, "_no_asset", False):
        del doc["asset"]
    if getattr(b, "_nan_translation", False):
        doc["nodes"][1]["translation"] = [float("nan"), 0, 0]
    text = getattr(b, "_raw_text", None) or json.dumps(doc, indent=1, sort_keys=True, allow_nan=True)
    open(path, "w", encoding="utf-8").write(text + "\n")
    return path


def main():
    expected = {}
    for name in CASES:
        path = build(name)
        _, pointer, word, code, _ = CASES[name]
        expected[os.path.basename(path)] = {"exit": code, "pointer": pointer, "contains": word}
    with open(os.path.join(HERE, "expected.json"), "w", encoding="utf-8") as f:
        json.dump(expected, f, indent=1, sort_keys=True)
        f.write("\n")


if __name__ == "__main__":
    main()
