"""Every mirrored payload's layout, read from the ctypes classes of :mod:`columba_agent.wire`:
size, alignment and each field's offset and size, in declaration order. The Rust test compares it
with ``columba_model::layout::payloads()`` field by field.

``python -m columba_agent.layout`` prints it as one JSON object.
"""
from __future__ import annotations

import ctypes
import json
import sys
from typing import Dict, List, Union

from . import wire


def of(cls) -> Dict[str, Union[str, int, List[list]]]:
    """The layout of one ctypes structure, from its field descriptors."""
    fields = []
    for entry in cls._fields_:
        name = entry[0]
        d = getattr(cls, name)
        fields.append([name, d.offset, d.size])
    return {
        "type_name": cls.type_name(),
        "size": ctypes.sizeof(cls),
        "align": ctypes.alignment(cls),
        "fields": fields,
    }


def table() -> Dict[str, dict]:
    """``{RustName: {"type_name", "size", "align", "fields": [[name, offset, size], ...]}}`` for
    every mirrored type, in the order of the Rust table."""
    return {cls.__name__: of(cls) for cls in wire.MIRRORED}


def dumps(t: Dict[str, dict]) -> str:
    """The table as JSON, a line per field."""
    types = []
    for name, l in t.items():
        fields = ",\n".join(f"   {json.dumps(f)}" for f in l["fields"])
        head = ", ".join(f"{json.dumps(k)}: {json.dumps(l[k])}" for k in ("type_name", "size", "align"))
        types.append(f" {json.dumps(name)}: {{{head}, \"fields\": [\n{fields}\n ]}}")
    return "{\n" + ",\n".join(types) + "\n}\n"


def main() -> int:
    try:
        sys.stdout.write(dumps(table()))
        sys.stdout.flush()
    except BrokenPipeError:
        return 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
