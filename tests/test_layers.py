"""The package's folders are its layers, and every import (lazy ones inside functions included)
points down them: reading, then evaluation, skinning, compaction, the engine, the formats, the
public API, the tools that look at files, the pytest plugin and, on top, the command line."""
import ast
import os

import gltfbake

ROOT = os.path.dirname(gltfbake.__file__)

# bottom to top; a module may import its own layer and those below it
LAYERS = [
    {"gltfbake.errors", "gltfbake.defaults"},
    {"gltfbake.io"},
    {"gltfbake.gltf"},
    {"gltfbake.evaluate"},
    {"gltfbake.skin"},
    {"gltfbake.compact"},
    {"gltfbake.engine"},
    {"gltfbake.formats"},
    {"gltfbake.api", "gltfbake"},  # load, bake, write: the library's entry, and the package's exports
    {"gltfbake.render"},  # pictures of bakes
    {"gltfbake.inspect"},  # info, compare (which draws its error maps with render), the VAT reader
    {"gltfbake.testing"},  # the pytest plugin
    {"gltfbake.cli", "gltfbake.__main__"},
    {"gltfbake.bench", "gltfbake.samples"},  # beside the flow: they use every layer, nothing uses them
]


def layer_of(module: str) -> int:
    """The layer of a module: that of its longest listed prefix."""
    best, found = -1, None
    for i, names in enumerate(LAYERS):
        for n in names:
            if (module == n or module.startswith(n + ".")) and len(n) > best:
                best, found = len(n), i
    assert found is not None, f"{module} is in no layer"
    return found


def modules():
    """(path, dotted module name, parsed tree) of every module of the package."""
    for folder, _, names in os.walk(ROOT):
        for n in names:
            if n.endswith(".py"):
                path = os.path.join(folder, n)
                rel = os.path.relpath(path, os.path.dirname(ROOT))[:-3].replace(os.sep, ".")
                with open(path, encoding="utf-8") as fh:
                    tree = ast.parse(fh.read())
                yield path, rel[: -len(".__init__")] if rel.endswith(".__init__") else rel, tree


def imports(path: str, module: str, tree):
    """(line, imported module) for every import in the file, wherever it stands."""
    package = module if path.endswith("__init__.py") else module.rsplit(".", 1)[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("gltfbake"):
                    yield node.lineno, a.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.startswith("gltfbake"):
                yield node.lineno, target


def test_every_import_points_down_the_layers():
    upward = []
    for path, module, tree in modules():
        mine = layer_of(module)
        for line, target in imports(path, module, tree):
            if target == "gltfbake" and module != "gltfbake":
                continue  # the package itself: only its version and error classes are light enough to import
            if layer_of(target) > mine:
                upward.append(f"{os.path.relpath(path, ROOT)}:{line} ({module}) imports {target}")
    assert not upward, "imports that point up the layers:\n" + "\n".join(upward)


def test_no_module_imports_another_modules_private_name():
    private = []
    for path, _, tree in modules():
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                for a in node.names:
                    if a.name.startswith("_") and not a.name.startswith("__") and a.name != "_interleave":
                        private.append(f"{os.path.relpath(path, ROOT)}:{node.lineno} imports {a.name}")
    assert not private, "\n".join(private)


def test_no_function_is_longer_than_sixty_lines():
    long = []
    for path, _, tree in modules():
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.end_lineno - node.lineno + 1 > 60:
                long.append(f"{os.path.relpath(path, ROOT)}:{node.lineno} {node.name}: {node.end_lineno - node.lineno + 1} lines")
    assert not long, "\n".join(long)


def test_writers_see_the_input_only_through_its_view():
    """A format reads the source file only through a bake's ``input`` (gltfbake.gltf.source.Input):
    never the asset, the document, its accessors or the parsed glTF, which is how a writer once
    re-read images with other checks than the reader's."""
    reach = []
    reading = ("gltfbake.gltf.document", "gltfbake.gltf.accessors", "gltfbake.gltf.model", "gltfbake.engine.asset")
    for path, module, tree in modules():
        if not module.startswith("gltfbake.formats"):
            continue
        for line, target in imports(path, module, tree):
            if target.startswith(reading):
                reach.append(f"{os.path.relpath(path, ROOT)}:{line} imports {target}")
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and node.attr in ("asset", "doc", "accessors"):
                reach.append(f"{os.path.relpath(path, ROOT)}:{node.lineno} reads .{node.attr}")
    assert not reach, "\n".join(reach)
