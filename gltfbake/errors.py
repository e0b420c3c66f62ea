"""Errors and warnings that name the file and the glTF element they are about.

Every problem with an input is raised as :class:`GltfError` carrying the file name and a JSON
pointer (RFC 6901) into the glTF document, so that a pipeline log line such as

    error: Fox.glb: /skins/0/inverseBindMatrices: accessor 12 has 20 matrices, skin has 24 joints

points straight at the offending element.  The command line turns these into one line on stderr
and an exit status (see :data:`EXIT_INVALID_INPUT` and friends); the library lets them propagate.
"""
from __future__ import annotations

import warnings

EXIT_INVALID_INPUT = 1  # the input is malformed or uses something gltfbake cannot honour
EXIT_USAGE = 2  # click's own status for bad options
EXIT_OUTPUT = 3  # the output could not be written (permissions, disk full, ...)
EXIT_COMPARE_MISMATCH = 4  # reserved for `gltfbake compare`


class GltfbakeError(Exception):
    """Base class of the errors gltfbake raises on purpose."""

    exit_code = EXIT_INVALID_INPUT


class GltfError(GltfbakeError):
    """The input asset is invalid or unsupported.

    ``pointer`` is a JSON pointer such as ``/skins/0/joints/3`` (or ``None`` for the file as a
    whole); ``file`` is the input's name as the user gave it.
    """

    def __init__(self, message: str, pointer: str | None = None, file: str | None = None):
        super().__init__(message)
        self.message = message
        self.pointer = pointer
        self.file = file

    def __str__(self) -> str:
        parts = [p for p in (self.file, self.pointer) if p]
        return ": ".join(parts + [self.message])


class OutputError(GltfbakeError):
    """The output could not be written."""

    exit_code = EXIT_OUTPUT


class UsageError(GltfbakeError):
    """Options that are valid one by one but not together, or not for this asset."""

    exit_code = EXIT_USAGE


class ParameterError(UsageError):
    """A parameter's value that does not fit (alone, with another's, or with the asset).

    ``parameter`` is the library's name for it (``fps``).  The message is a template naming
    parameters as ``{name}`` fields and values as keyword fields (``{value}``): ``str()`` names
    the parameters as the library does (``fps must be ...``), :meth:`render` as a caller does
    (the command line: ``--fps must be ...``).  Values are filled in by the template, so a
    value holding braces is shown as it is."""

    def __init__(self, template: str, parameter: str, **values):
        self.template, self.parameter, self.values = template, parameter, values
        super().__init__(self.render())

    def parameters(self) -> list:
        """The parameters the message names, the first the one at fault."""
        import string

        named = [f for _, f, _, _ in string.Formatter().parse(self.template) if f and f not in self.values]
        return list(dict.fromkeys([self.parameter, *named]))

    def render(self, names: dict | None = None) -> str:
        """The message with each parameter called ``names[parameter]`` (its own name if absent)."""
        names = names or {}
        return self.template.format(**{p: names.get(p, p) for p in self.parameters()}, **self.values)


class GltfWarning(UserWarning):
    """A problem the bake tolerates (the result is still well defined)."""


def warn(message: str, pointer: str | None = None, file: str | None = None) -> None:
    """Issue a :class:`GltfWarning` with the same ``file: pointer: message`` shape as errors,
    located at the caller's line outside gltfbake (the library user's ``gltfbake.write(...)``,
    not the writer's own line, which Python would print with it)."""
    parts = [p for p in (file, pointer) if p]
    warnings.warn(": ".join(parts + [message]), GltfWarning, stacklevel=_outside())


def _outside() -> int:
    """The ``stacklevel`` of the nearest frame outside this package (past the top: Python then
    names no line, as for the command line, which prints its own ``warning:`` lines)."""
    import os
    import sys
    import types

    root = os.path.dirname(os.path.abspath(__file__)) + os.sep
    frame: types.FrameType | None = sys._getframe(2)  # (warn's caller: level 2)
    level = 2
    while frame is not None and os.path.abspath(frame.f_code.co_filename).startswith(root):
        frame, level = frame.f_back, level + 1
    return level
