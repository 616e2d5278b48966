"""MJCF text as MuJoCo Menagerie writes it: short numbers, no identity poses, comments.

`tidy` takes the text MjSpec.to_xml saves as written (compiler savecompiled="false":
every number exact, `fromto` and `<position>` kept as built) and rewrites it:

- every number with the fewest significant digits that read back within 1e-15 of its
  scale: the largest magnitude in its attribute and, for lengths, the model's size.
  Float noise such as 0.6000000000000001 or 2.5e-17 goes, and the file compiles to the
  model that was built to round-off (tests/mjcf/test_export.py compares every array);
- no `pos="0 0 0"` or `quat="1 0 0 0"` where they are the default;
- comments, since to_xml drops them (the MuJoCo manual, Model Encoding & Saving).
"""

from __future__ import annotations

import textwrap
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from typing import Any

# One part in 1e15 of a number's scale: at least 4 ulp, far below any physical meaning.
RELATIVE_TOLERANCE = 1e-15
# Attributes in metres, whose round-off is that of the model's size (a coordinate near 0
# carries the round-off of the large coordinates it was computed from).
_LENGTHS = frozenset({"pos", "fromto", "size", "ctrlrange", "ctrl", "qpos", "extent", "center"})
# Elements whose pos / quat default to the identity (an inertial needs its pos).
_POSED = frozenset({"body", "site", "geom", "camera", "light", "frame"})
_IDENTITY = {"pos": "0 0 0", "quat": "1 0 0 0"}


def short_number(value: float, tolerance: float) -> str:
    """The shortest decimal text of `value` that reads back within `tolerance` of it."""
    if abs(value) <= tolerance:
        return "0"
    chosen = value
    for digits in range(1, 18):
        candidate = float(f"{value:.{digits}g}")
        if abs(candidate - value) <= tolerance:
            chosen = candidate
            break
    # repr: positional from 1e-4 to 1e16 (30, not 3e+01), the shortest digits of the float.
    text = repr(chosen).removesuffix(".0")
    mantissa, _, exponent = text.partition("e")
    if exponent:  # 1e-05 -> 1e-5, as MuJoCo and Menagerie write exponents
        sign = "-" if exponent.startswith("-") else ""
        text = f"{mantissa.removesuffix('.0')}e{sign}{exponent.lstrip('+-').lstrip('0') or '0'}"
    return text


def _numbers(text: str) -> list[float] | None:
    try:
        return [float(token) for token in text.split()] or None
    except ValueError:
        return None


def _short_attribute(name: str, text: str, size: float) -> str:
    values = _numbers(text)
    if values is None:
        return text
    scale = max(abs(v) for v in values)
    if name in _LENGTHS:
        scale = max(scale, size)
    tolerance = RELATIVE_TOLERANCE * scale
    return " ".join(short_number(v, tolerance) for v in values)


def _comment(text: str, depth: int) -> ET.Element[Any]:
    """A comment wrapped to 100 columns at the indentation of `depth`."""
    indent = "  " * depth
    lines = textwrap.wrap(text, width=100 - len(indent) - 5)
    if len(lines) == 1:
        return ET.Comment(f" {lines[0]} ")
    body = "".join(f"\n{indent}     {line}" for line in lines)
    return ET.Comment(body + f"\n{indent}")


def _depths(root: ET.Element) -> dict[int, int]:
    out = {id(root): 0}
    for parent in root.iter():
        for child in parent:
            out[id(child)] = out[id(parent)] + 1
    return out


def tidy(xml: str, size: float, comments: Mapping[str, str]) -> str:
    """Rewrite `xml` (module doc). `size` [m]: the model's size, the scale of its lengths.

    `comments`: an ElementTree path from the root (e.g. "worldbody/body", "actuator") to
    the text of a comment placed before the first element it finds; "" is the top.
    """
    root = ET.fromstring(xml)
    for elem in root.iter():
        for name, text in list(elem.attrib.items()):
            short = _short_attribute(name, text, size)
            if elem.tag in _POSED and _IDENTITY.get(name) == short:
                del elem.attrib[name]
            else:
                elem.set(name, short)
    depths = _depths(root)
    parents = {id(child): parent for parent in root.iter() for child in parent}
    for path, text in comments.items():
        if not path:
            root.insert(0, _comment(text, 1))
            continue
        target = root.find(path)
        if target is None:
            continue
        parent = parents[id(target)]
        parent.insert(list(parent).index(target), _comment(text, depths[id(target)]))
    ET.indent(root, space="  ")
    # A blank line between top-level sections, none between a comment and its element.
    for child in root[:-1]:
        if isinstance(child.tag, str):  # a comment's tag is the ET.Comment factory
            child.tail = "\n\n  "
    return ET.tostring(root, encoding="unicode") + "\n"
