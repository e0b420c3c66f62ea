"""Numbers the glTF 2.0 specification defines, named once for the reader and the writers."""
from __future__ import annotations

# GLB container (glTF 2.0, section 4.4)
GLB_MAGIC = b"glTF"
CHUNK_JSON = 0x4E4F534A  # "JSON"
CHUNK_BIN = 0x004E4942  # "BIN\0"

# accessor.componentType
BYTE, UNSIGNED_BYTE, SHORT, UNSIGNED_SHORT, UNSIGNED_INT, FLOAT = 5120, 5121, 5122, 5123, 5125, 5126
COMPONENT_NAMES = {BYTE: "BYTE", UNSIGNED_BYTE: "UNSIGNED_BYTE", SHORT: "SHORT", UNSIGNED_SHORT: "UNSIGNED_SHORT",
                   UNSIGNED_INT: "UNSIGNED_INT", FLOAT: "FLOAT"}


def component_name(c) -> str:
    """``UNSIGNED_INT`` for 5125: messages name component types as the spec and exporters do."""
    return COMPONENT_NAMES.get(c, repr(c)) if isinstance(c, int) else repr(c)

# bufferView.target
ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER = 34962, 34963

# primitive.mode
POINTS, LINES, LINE_LOOP, LINE_STRIP, TRIANGLES, TRIANGLE_STRIP, TRIANGLE_FAN = range(7)
MODE_NAMES = {POINTS: "POINTS", LINES: "LINES", LINE_LOOP: "LINE_LOOP", LINE_STRIP: "LINE_STRIP",
              TRIANGLES: "TRIANGLES", TRIANGLE_STRIP: "TRIANGLE_STRIP", TRIANGLE_FAN: "TRIANGLE_FAN"}
