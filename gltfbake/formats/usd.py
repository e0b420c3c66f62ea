"""USD output (``--format usd``, or ``.usda`` / ``.usdc`` / ``.usd``; ``.usd`` is the binary crate
format): the bake as point time samples, for film, VFX and DCC pipelines.  Needs usd-core
(``pip install "gltfbake[usd]"``).

- One ``UsdGeomMesh`` per baked primitive under the root ``Xform`` ``/Bake`` (the default prim),
  named by :func:`gltfbake.io.names.primitive_names` (every format's rule), its key in ``customData``:
  ``faceVertexCounts``, ``faceVertexIndices``, ``points`` and ``normals`` as time samples (per
  vertex, or ``uniform``, one per face, for a flat primitive), ``extent`` per time sample,
  ``primvars:st`` from TEXCOORD_0 (V flipped, as USD's texture space has it),
  ``primvars:displayColor`` from the base colour, ``orientation = rightHanded`` (glTF's
  counter-clockwise front faces), ``subdivisionScheme = none`` (the triangles are the surface),
  and a ``UsdPreviewSurface`` material per glTF material (named as in the glTF file, made a
  unique identifier: two names alike are two materials) with the base-colour texture (copied
  beside the file).
- Stage metadata: ``upAxis = Y``, ``metersPerUnit = 1``, ``timeCodesPerSecond`` = the bake's fps,
  start and end time codes; a sample's time code is seconds x fps (uneven ``--times`` land on
  fractional codes, which USD allows); codes that are not finite or not increasing are refused
  (USD keys a sample by its code: a repeated one would drop a frame).
- The output is the name given, which must end ``.usd``, ``.usda`` or ``.usdc``.
- ``--all-animations`` writes one file per clip, ``<stem>_<clip>.<ext>``: a clip is a time range
  of its own, and a stage has one (variants would share one start and end).  The clips' files
  share one copy of each texture, ``<stem>_texture<i>.<ext>``.
- Written atomically.  usd-core holds a layer in memory until it is saved, so a bake is authored
  a chunk of frames at a time but the file is written whole at the end.  ``.usda`` is the same
  bytes for the same bake; the crate format is too, as usd-core writes it (tested).
"""
from __future__ import annotations

import os

import numpy as np

from ..errors import UsageError
from ..io.names import identifiers, primitive_names
from . import WriteReport, collector_paused
from ..io.atomic import atomic_file, atomic_path
from ..gltf.source import MIME_EXT
from ..skin import kernel

EXTENSIONS = (".usd", ".usda", ".usdc")


def _pxr():
    """usd-core's modules, imported within a critical section: its module loader catches
    whatever an import raises and prints it as a warning, so a Ctrl-C or SIGTERM raised during
    the import would be lost (the bake would go on and write); held, it lands as the import ends."""
    from ..io import critical

    try:
        with critical.section():
            from pxr import Gf, Sdf, Usd, UsdGeom, UsdShade, Vt
    except ImportError:
        raise UsageError('USD output needs usd-core: pip install "gltfbake[usd]"') from None
    return Gf, Sdf, Usd, UsdGeom, UsdShade, Vt


def usd_path(path) -> str:
    """``path`` as a USD output name, refused (a usage error) unless it ends in ``.usd``,
    ``.usda`` or ``.usdc``: USD readers tell a layer's format by its extension, and writing any
    other name than the one given could overwrite an unrelated file."""
    path = os.fspath(path)
    if os.path.splitext(path)[1].lower() not in EXTENSIONS:
        raise UsageError(f"{path}: USD output is named .usd, .usda or .usdc (USD readers tell the format by the "
                         "extension)")
    return path


def clip_paths(path, labels) -> list:
    """The file of each clip label (``None``: the single clip's, ``path`` itself)."""
    stem, ext = os.path.splitext(os.fspath(path))
    return [os.fspath(path) if label is None else f"{stem}_{label}{ext}" for label in labels]


def check_time_codes(bake) -> np.ndarray:
    """The bake's time codes (seconds x fps), refused unless finite and increasing: USD keys a
    time sample by its code, so a repeated code would drop a frame."""
    with np.errstate(over="ignore", invalid="ignore"):
        codes = np.asarray(bake.times, np.float64) * float(bake.fps)
    if not np.all(np.isfinite(codes)):
        raise UsageError(f"USD time codes are seconds x fps; {float(np.max(np.abs(bake.times))):.6g} s at "
                         f"{float(bake.fps):g} fps is not a finite number (--times, --fps)")
    if len(codes) > 1 and np.any(np.diff(codes) <= 0):
        raise UsageError("USD output needs increasing, distinct times (a time sample per time code); sort --times "
                         "and remove repeats")
    return codes


def write_usd(bakes, path, normals: bool = True) -> WriteReport:
    """``bakes``: a Bake, or [(label, Bake)] (one file per clip).  Returns the writer's report."""
    _pxr()
    path = usd_path(path)
    if not isinstance(bakes, list):
        bakes = [(None, bakes)]
    for _, bake in bakes:  # every clip's codes before any is authored
        check_time_codes(bake)
    files, frames = [], 0
    textures: dict = {}  # texture index -> (file name beside the output, full path) or None, shared by the clips
    for (_, bake), target in zip(bakes, clip_paths(path, [label for label, _ in bakes])):
        files += _write_one(bake, target, normals, path, textures)
        frames += len(bake.times)
    from ..io.atomic import pending_path

    files += [t[1] for t in textures.values() if t is not None]
    return WriteReport(files, sum(os.path.getsize(pending_path(f)) for f in files), frames)


def _write_one(bake, path: str, normals: bool, output: str, textures: dict) -> list:
    Gf, Sdf, Usd, UsdGeom, UsdShade, Vt = _pxr()
    fps = float(bake.fps)
    codes = check_time_codes(bake)
    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    stage.SetTimeCodesPerSecond(fps)
    stage.SetFramesPerSecond(fps)
    stage.SetStartTimeCode(float(codes.min()))
    stage.SetEndTimeCode(float(codes.max()))
    root = UsdGeom.Xform.Define(stage, "/Bake")
    stage.SetDefaultPrim(root.GetPrim())
    root.GetPrim().SetCustomDataByKey("gltfbake", {"input": bake.input.name, "times_rule": bake.rule,
                                                   "space": bake.space, "skinning": bake.skinning})
    names = primitive_names(bake.prims)
    index = {pr.key: bake.input.material_index(pr.geom.mesh, pr.geom.primitive) for pr in bake.prims}
    used = list(dict.fromkeys(m for m in index.values() if m is not None))
    # unique as the MTL writer makes them: two materials never share one prim (and one colour)
    # the scope's name is one no mesh has (a node named "Materials" would be the materials' parent)
    taken = {n.lower() for n in names.values()}
    scope = next(c for c in ("Materials", *(f"Materials_{i}" for i in range(2, len(taken) + 3))) if c.lower() not in taken)
    mat_names = dict(zip(used, identifiers([bake.input.material_name(m) for m in used],
                                           [f"material{m}" for m in used])))
    materials: dict = {}
    meshes: dict = {}
    for pr in bake.prims:
        meshes[pr.key] = _mesh(stage, f"/Bake/{names[pr.key]}", bake, pr, normals)
        m = index[pr.key]
        if m is not None:
            if m not in materials:  # defined where first bound: the prims' order in the file
                materials[m] = _material(stage, bake, m, f"/Bake/{scope}/{mat_names[m]}", output, textures)
            UsdShade.MaterialBindingAPI.Apply(meshes[pr.key].GetPrim()).Bind(materials[m])
            rgb = bake.input.base_color(m)[0][:3]
            meshes[pr.key].CreateDisplayColorPrimvar(UsdGeom.Tokens.constant).Set(Vt.Vec3fArray([Gf.Vec3f(*rgb)]))
    with collector_paused():
        _author_points(bake, meshes, codes, normals)
    with atomic_path(path) as tmp:
        _export(stage, tmp, path)
    return [path]


def _author_points(bake, meshes: dict, codes, normals: bool) -> None:
    """Points, extents and normals as time samples, a chunk of frames at a time, written into
    the root layer in one change block per chunk (through the stage each sample cost a change
    notice: a many-primitive bake sets three samples per primitive and frame)."""
    _, Sdf, _, UsdGeom, _, Vt = _pxr()
    if not meshes:
        return
    layer = next(iter(meshes.values())).GetPrim().GetStage().GetRootLayer()
    paths = {key: (m.GetPointsAttr().GetPath(), m.GetExtentAttr().GetPath(), m.GetNormalsAttr().GetPath())
             for key, m in meshes.items()}
    for s, e, chunk in bake.chunks(bake.chunk_frames()):  # (not ahead: a second chunk in memory, no gain measured)
        with Sdf.ChangeBlock():
            for pr in bake.prims:
                pos, nrm = chunk[pr.key]
                points, extent, normal = paths[pr.key]
                bounds = _extents(pos[:e - s])
                # (Vt converts a buffer element by element, one index per dimension: flat is faster)
                for k in range(e - s):
                    code = float(codes[s + k])
                    pts = Vt.Vec3fArray.FromNumpy(pos[k].reshape(-1))
                    layer.SetTimeSample(points, code, pts)
                    layer.SetTimeSample(extent, code, UsdGeom.Mesh.ComputeExtent(pts) if bounds[k] is None
                                        else Vt.Vec3fArray.FromNumpy(bounds[k].reshape(-1)))
                    if normals and nrm is not None:
                        layer.SetTimeSample(normal, code, Vt.Vec3fArray.FromNumpy(nrm[k].reshape(-1)))


def _extents(pos: np.ndarray) -> list:
    """Each frame's [min, max] [2, 3] of ``pos`` [f, V, 3] (UsdGeom's ComputeExtent's values),
    for the whole chunk at once (in one pass of the C module where it runs); None for a frame
    with a -0.0 (which of two equal zeros a reduction keeps depends on its order: ComputeExtent's
    is then asked)."""
    f = len(pos)
    stats = kernel.delta_stats(pos)
    if stats is not None and not np.any(stats[3] & 2):  # (a NaN: numpy's bounds, below)
        _, lo, hi, flags = stats
        both, odd = np.stack([lo, hi], axis=1), (flags != 0).tolist()
    else:
        cols = np.ascontiguousarray(pos.transpose(0, 2, 1), np.float32)  # (numpy reduces a contiguous last axis fastest)
        both = np.stack([cols.min(axis=2), cols.max(axis=2)], axis=1)
        odd = np.any(cols.reshape(f, -1).view(np.int32) == np.int32(-2**31), axis=1).tolist()  # -0.0: the sign bit alone
    return [None if odd[k] else both[k] for k in range(len(pos))]


def _export(stage, tmp: str, path: str) -> None:
    """Save the stage to ``tmp``; usd-core's write errors (a full disk: one exception carrying
    every failed write) become one line naming ``path`` and the first reason."""
    import re

    from pxr import Tf

    from ..errors import OutputError

    fmt = "usda" if path.lower().endswith(".usda") else "usdc"
    try:
        ok = stage.GetRootLayer().Export(tmp, "", {"format": fmt})
    except Tf.ErrorException as exc:
        reason = re.search(r"writing file: ([^'\n]+)", str(exc))
        raise OutputError(f"cannot write {path}: {reason.group(1) if reason else 'usd-core could not save it'}") from None
    if not ok:
        raise OutputError(f"cannot write {path}: usd-core could not save it")


def _mesh(stage, prim_path: str, bake, pr, normals: bool):
    _, Sdf, _, UsdGeom, _, Vt = _pxr()

    mesh = UsdGeom.Mesh.Define(stage, prim_path)
    mesh.GetPrim().SetCustomDataByKey("gltfbake:key", pr.key)
    tri = pr.geom.triangles
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(tri), 3, np.int32)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(np.ascontiguousarray(tri.reshape(-1), np.int32)))
    mesh.CreateOrientationAttr(UsdGeom.Tokens.rightHanded)
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    mesh.CreatePointsAttr()
    mesh.CreateExtentAttr()
    if normals and bake.normals:
        mesh.CreateNormalsAttr()
        mesh.SetNormalsInterpolation(UsdGeom.Tokens.uniform if pr.flat else UsdGeom.Tokens.vertex)
    uv = bake.input.texcoords_flipped(pr.geom.mesh, pr.geom.primitive)
    if uv is not None:
        st = UsdGeom.PrimvarsAPI(mesh).CreatePrimvar("st", Sdf.ValueTypeNames.TexCoord2fArray,
                                                     UsdGeom.Tokens.vertex)
        st.Set(Vt.Vec2fArray.FromNumpy(np.ascontiguousarray(uv, np.float32)))
    return mesh


def _texture_file(bake, tex: object, m: int, output: str, textures: dict):
    """The file name (beside ``output``) of texture ``tex``'s image, copied there once for every
    clip's file; None where it cannot be carried over (warned once)."""
    if tex not in textures:
        found = bake.input.texture_image(tex, f"/materials/{m}/pbrMetallicRoughness/baseColorTexture/index")
        textures[tex] = None
        if found is not None:
            data, mime, _ = found
            image = f"{os.path.splitext(os.path.basename(output))[0]}_texture{tex}{MIME_EXT.get(mime, '.bin')}"
            full = os.path.join(os.path.dirname(output), image)  # beside it, named as the output was
            with atomic_file(full) as fh:
                fh.write(data)
            textures[tex] = (image, full)
    return None if textures[tex] is None else textures[tex][0]


def _material(stage, bake, m: int, where: str, output: str, textures: dict):
    """A UsdPreviewSurface for glTF material ``m`` at prim path ``where``: its base colour,
    and its base-colour texture copied beside the USD file."""
    Gf, Sdf, Usd, UsdGeom, UsdShade, Vt = _pxr()
    mat = UsdShade.Material.Define(stage, where)
    shader = UsdShade.Shader.Define(stage, f"{where}/Surface")
    shader.CreateIdAttr("UsdPreviewSurface")
    (r, g, b, a), tex = bake.input.base_color(m)
    shader.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).Set(Gf.Vec3f(r, g, b))
    shader.CreateInput("opacity", Sdf.ValueTypeNames.Float).Set(float(a))
    mat.CreateSurfaceOutput().ConnectToSource(shader.ConnectableAPI(), "surface")
    image = None if tex is None else _texture_file(bake, tex, m, output, textures)
    if image is not None:
        reader = UsdShade.Shader.Define(stage, f"{where}/Texcoords")
        reader.CreateIdAttr("UsdPrimvarReader_float2")
        reader.CreateInput("varname", Sdf.ValueTypeNames.String).Set("st")
        texture = UsdShade.Shader.Define(stage, f"{where}/BaseColor")
        texture.CreateIdAttr("UsdUVTexture")
        texture.CreateInput("file", Sdf.ValueTypeNames.Asset).Set(Sdf.AssetPath("./" + image))
        texture.CreateInput("sourceColorSpace", Sdf.ValueTypeNames.Token).Set("sRGB")
        texture.CreateInput("st", Sdf.ValueTypeNames.Float2).ConnectToSource(reader.ConnectableAPI(), "result")
        texture.CreateOutput("rgb", Sdf.ValueTypeNames.Float3)
        shader.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).ConnectToSource(texture.ConnectableAPI(),
                                                                                      "rgb")
    return mat
