"""``gltfbake batch``: many inputs, one output pattern, several processes."""
from __future__ import annotations

import os
import sys

import click

from . import main, show_warnings
from .options import bake_kwargs, bake_options, size_text


def _job(args):
    """One file, in a worker process: returns (input, output, error or None, bytes)."""
    import warnings

    from ..errors import GltfbakeError, GltfWarning
    from ..pipeline import bake_file

    input, output, kwargs, strict = args
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("error" if strict else "always", GltfWarning)
        try:
            parent = os.path.dirname(output)
            if parent and kwargs.get("fmt") not in ("obj", "pc2", "mdd"):
                os.makedirs(parent, exist_ok=True)
            info = bake_file(input, output, **kwargs)
            return input, output, None, info["bytes"], [str(w.message) for w in caught]
        except (GltfbakeError, GltfWarning) as exc:
            return input, output, str(exc), 0, [str(w.message) for w in caught]
        except MemoryError:
            return input, output, f"{os.path.basename(input)}: out of memory", 0, []
        except Exception as exc:  # noqa: BLE001 - one broken file must not stop the others
            return input, output, f"{os.path.basename(input)}: internal error ({type(exc).__name__}: {exc})", 0, []


def output_for(pattern: str, input: str) -> str:
    stem = os.path.splitext(os.path.basename(input))[0]
    try:
        return pattern.format(stem=stem, name=os.path.basename(input), dir=os.path.dirname(input) or ".")
    except (KeyError, IndexError, ValueError) as exc:
        raise click.BadParameter(f"bad pattern {pattern!r}: use {{stem}}, {{name}} or {{dir}} ({exc})") from None


@main.command()
@click.argument("inputs", nargs=-1, required=True, type=click.Path(dir_okay=False))
@click.option("-o", "--output", "pattern", required=True,
              help="Output pattern with {stem}, {name} or {dir} of each input, e.g. 'out/{stem}.npz'.")
@click.option("-j", "--jobs", type=click.IntRange(min=1), default=1, help="Files baked at once (processes).")
@bake_options
@click.option("-q", "--quiet", is_flag=True, help="Print only the failures.")
def batch(inputs, pattern, jobs, quiet, **options):
    """Bake every INPUT to the file named by the output pattern, each independently: a file
    that fails is reported and the others go on; the exit status is 1 if any failed.

    \b
    Examples:
      gltfbake batch assets/*.glb -o 'baked/{stem}.npz' --jobs 2
      gltfbake batch rigs/*.gltf -o 'replay/{stem}.glb' --fps 24
    """
    show_warnings(quiet, options["strict"])
    kwargs = bake_kwargs(options)
    outputs = [output_for(pattern, i) for i in inputs]
    if len(set(outputs)) != len(outputs):
        raise click.BadParameter("the pattern gives two inputs the same output; add {dir} or {name}",
                                 param_hint="'-o'")
    from ..writers import infer_format

    infer_format(outputs[0], kwargs["fmt"])
    tasks = [(i, o, kwargs, options["strict"]) for i, o in zip(inputs, outputs)]
    failed = 0
    if jobs == 1:
        results = map(_job, tasks)
    else:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        # "spawn": workers start clean (no inherited BLAS thread pools); results come back in order.
        pool = ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("spawn"))
        results = pool.map(_job, tasks)
    for input, output, error, size, warned in results:
        for w in warned if not quiet else []:
            click.echo(f"warning: {w}", err=True)
        if error:
            failed += 1
            click.echo(f"error: {error}", err=True)
        elif not quiet:
            click.echo(f"wrote {output}: {size_text(size)}", err=True)
    if jobs > 1:
        pool.shutdown()
    if not quiet or failed:
        click.echo(f"{len(inputs) - failed} of {len(inputs)} baked" + (f", {failed} failed" if failed else ""), err=True)
    sys.exit(1 if failed else 0)
