"""Malformed and hostile input: one clear line, the right exit status and JSON pointer, no output.

``tests/malformed/`` is our own corpus (one defect per file, rebuilt by its build_corpus.py);
``../shared/assets/invalid/`` is the Khronos glTF-Validator's, each with the validator's report.
"""
import json
import os

import numpy as np
import pytest
from click.testing import CliRunner

from gltfbake.cli import main
from shared import shared_dir

HERE = os.path.dirname(os.path.abspath(__file__))
CORPUS = os.path.join(HERE, "malformed")
with open(os.path.join(CORPUS, "expected.json"), encoding="utf-8") as fh:
    EXPECTED = json.load(fh)


def bake(path, out, *args):
    r = CliRunner().invoke(main, ["bake", str(path), "-o", str(out), *args])
    assert r.exception is None or isinstance(r.exception, SystemExit), r.exception  # no traceback
    return r


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_malformed_file_gives_one_error_line_and_its_exit_code(name, tmp_path):
    exp = EXPECTED[name]
    out = tmp_path / "out.npz"
    path = os.path.join(CORPUS, name)  # errors name the input as given
    r = bake(path, out)
    assert r.exit_code == exp["exit"], r.output
    errors = [line for line in r.stderr.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1, r.stderr
    noise = [line for line in r.stderr.splitlines() if line and not line.startswith(("error: ", "warning: "))]
    assert noise == [], r.stderr  # e.g. numpy's RuntimeWarnings about the overflow being reported
    assert r.stdout == ""
    msg = errors[0]
    assert msg.startswith(f"error: {path}: ")
    if exp["pointer"]:
        assert msg.startswith(f"error: {path}: {exp['pointer']}: "), msg
    assert exp["contains"] in msg
    assert not out.exists() and os.listdir(tmp_path) == []


def test_weights_not_summing_to_one_warn_and_strict_refuses(tmp_path):
    from gltfbake.samples import arm2d

    b = arm2d(segments=2)
    acc = b.gltf["accessors"][b.gltf["meshes"][0]["primitives"][0]["attributes"]["WEIGHTS_0"]]
    view = b.gltf["bufferViews"][acc["bufferView"]]
    w = np.frombuffer(bytes(b.binary[view["byteOffset"]:view["byteOffset"] + view["byteLength"]]), "<f4").copy()
    w *= 0.5
    b.binary[view["byteOffset"]:view["byteOffset"] + view["byteLength"]] = w.tobytes()
    src = tmp_path / "half.glb"
    b.save(src)
    r = bake(src, tmp_path / "a.npz")
    assert r.exit_code == 0 and "weights that do not sum to 1; renormalised" in r.stderr
    r = bake(src, tmp_path / "b.npz", "--strict")
    assert r.exit_code == 1 and not (tmp_path / "b.npz").exists()
    assert f"error: {src}: /meshes/0/primitives/0: " in r.stderr


def test_unknown_optional_extensions_are_ignored(tmp_path):
    from gltfbake.samples import arm2d

    b = arm2d(segments=2)
    b.gltf["extensionsUsed"] = ["EXT_made_up"]
    b.gltf["nodes"][0]["extensions"] = {"EXT_made_up": {"x": 1}}
    b.save(tmp_path / "ext.glb")
    assert bake(tmp_path / "ext.glb", tmp_path / "o.npz").exit_code == 0


def test_input_is_never_modified(tmp_path):
    src = os.path.join(CORPUS, "sampler_times_nan.gltf")
    before = open(src, "rb").read()
    bake(src, tmp_path / "o.npz")
    assert open(src, "rb").read() == before


INVALID = []
if shared_dir():
    folder = os.path.join(shared_dir(), "assets", "invalid")
    INVALID = sorted(f for f in os.listdir(folder) if f.endswith((".gltf", ".glb")))


@pytest.mark.skipif(not INVALID, reason="../shared is not beside this clone (validator corpus absent)")
@pytest.mark.parametrize("name", INVALID)
def test_a_file_the_validator_rejects_is_one_error_line_exit_1(name, tmp_path):
    folder = os.path.join(shared_dir(), "assets", "invalid")
    with open(os.path.join(folder, name + ".report.json"), encoding="utf-8") as fh:
        report = json.load(fh)
    pointers = {m.get("pointer") for m in report["issues"]["messages"] if m["severity"] == 0}
    out = tmp_path / "out.npz"
    path = os.path.join(folder, name)
    r = bake(path, out)
    assert r.exit_code == 1 and not out.exists(), r.output
    (msg,) = [line for line in r.stderr.splitlines() if line.startswith("error: ")]
    assert msg.startswith(f"error: {path}: ")
    rest = msg[len(f"error: {path}: "):]
    if rest.startswith("/"):
        # the element we name is one the validator names (or inside one)
        ours = rest.split(": ")[0]
        assert any(ours == p or ours.startswith(p + "/") or p.startswith(ours + "/") for p in pointers), (ours, pointers)
    else:
        # These files have no mesh: nothing would be written, and that is what we say.
        assert rest.startswith("nothing to bake"), msg
        assert not json.load(open(os.path.join(folder, name), encoding="utf-8")).get("meshes")


def _triangle_doc():
    from gltfbake.samples import arm2d

    b = arm2d(segments=2)
    return b.document(), bytes(b.binary)


@pytest.mark.parametrize("levels, code", [(96, 0), (97, 1), (500, 1), (900, 1)])
def test_json_nested_deeper_than_gltfbake_reads_is_one_line(tmp_path, levels, code):
    """Material extras are copied whole into the replay: 500 levels overflowed the copy's
    recursion; the limit (100 levels of the whole document) is checked on reading."""
    from shared import write_gltf

    doc, blob = _triangle_doc()
    deep = {}
    for _ in range(levels):
        deep = {"a": deep}
    doc["materials"] = [{"extras": deep}]  # document, materials, material, extras, then `levels` more
    write_gltf(tmp_path / "deep.glb", doc, blob)
    r = bake(tmp_path / "deep.glb", tmp_path / "o.glb")
    assert r.exit_code == code, r.output
    if code:
        (line,) = r.stderr.splitlines()
        assert line.startswith(f"error: {tmp_path / 'deep.glb'}: /materials/0/extras/" + "a/" * 90), line
        assert line.endswith(": the JSON nests more than 100 levels deep") and not (tmp_path / "o.glb").exists()
    r = CliRunner().invoke(main, ["info", str(tmp_path / "deep.glb")])
    assert r.exit_code == code, r.output


def test_a_count_past_float_range_is_one_line(tmp_path):
    """10^400 elements: the size check's message must not turn it into a float."""
    from shared import write_gltf

    doc, blob = _triangle_doc()
    doc["accessors"].append({"componentType": 5125, "count": 10**400, "type": "SCALAR"})
    doc["meshes"][0]["primitives"][0]["indices"] = len(doc["accessors"]) - 1
    write_gltf(tmp_path / "huge.glb", doc, blob)
    r = bake(tmp_path / "huge.glb", tmp_path / "o.npz")
    assert r.exit_code == 1, r.output
    (line,) = r.stderr.splitlines()
    assert line.startswith(f"error: {tmp_path / 'huge.glb'}: the bake would hold about 10^") and "--max-output-gb" in line
