"""``gltfbake info``: what an asset holds, for people (text) or scripts (``--json``)."""
from __future__ import annotations

import json

import click

from . import main, show_warnings


@main.command()
@click.argument("input", type=click.Path(dir_okay=False))
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON instead of text.")
@click.option("-q", "--quiet", is_flag=True, help="Do not print warnings.")
def info(input, as_json, quiet):
    """Summarise INPUT: scenes, meshes, skins and animation channels.

    \b
    Example:
      gltfbake info Fox.glb --json | jq '.animations[].name'
    """
    show_warnings(quiet)
    from ..api import load
    from ..inspect.info import format_text, summarize

    s = summarize(load(input))
    click.echo(json.dumps(s, indent=1, sort_keys=True) if as_json else format_text(s))
