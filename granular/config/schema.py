"""A small declarative schema: every config key with its type, default, unit, range and
meaning. Validation and the reference page (docs/config.md) both come from here, so the
documentation cannot drift from what is accepted."""
from __future__ import annotations

import math
import reprlib
from dataclasses import dataclass, field
from typing import Any


class ConfigError(ValueError):
    """A user mistake in a config: the message names the key, the bad value and what is valid."""


REQUIRED = object()  # marks a field without default

_SHORT = reprlib.Repr()
_SHORT.maxlevel, _SHORT.maxlist, _SHORT.maxdict, _SHORT.maxstring, _SHORT.maxother = \
    3, 6, 6, 60, 60


def shown(value) -> str:
    """`value` as an error message prints it: one line, at most 120 characters (a value built
    through YAML aliases can be astronomically long)."""
    text = _SHORT.repr(value)
    return text if len(text) <= 120 else text[:117] + "..."


@dataclass
class Field:
    name: str
    kind: str   # "float", "int", "bool", "str", "choice", "float|null", "int|null",
    #             "vector|" (dim numbers or null)
    doc: str
    default: Any = REQUIRED
    unit: str = ""
    choices: tuple = ()
    minimum: float | None = None
    exclusive_minimum: bool = False
    maximum: float | None = None

    def valid_text(self) -> str:
        if self.kind == "choice":
            return "one of " + ", ".join(repr(c) for c in self.choices)
        text = {"float": "a number", "int": "a whole number", "bool": "true or false",
                "str": "a string", "vector|": "a list of dim numbers",
                "float|null": "a number or null", "int|null": "a whole number or null"}[self.kind]
        if self.minimum is not None:
            text += f" {'>' if self.exclusive_minimum else '>='} {self.minimum:g}"
        if self.maximum is not None:
            text += f" and <= {self.maximum:g}"
        return text

    def check(self, value, key: str, dim: int | None):
        given = value

        def fail(reason=None):
            raise ConfigError(f"{key}: got {shown(given)}; "
                              f"{reason or 'expected ' + self.valid_text()}")

        if self.kind in ("float|null", "int|null", "vector|") and value is None:
            return None
        if self.kind in ("float", "float|null"):
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                fail()
            value = float(value)
            if not math.isfinite(value):
                fail()
        elif self.kind in ("int", "int|null"):
            if isinstance(value, bool) or not isinstance(value, int):
                if isinstance(value, float) and value.is_integer():
                    value = int(value)
                else:
                    fail()
        elif self.kind == "bool":
            if not isinstance(value, bool):
                fail()
        elif self.kind == "str":
            if not isinstance(value, str) or not value:
                fail()
        elif self.kind == "choice":
            if value not in self.choices:
                fail()
        elif self.kind == "vector|":
            if not isinstance(value, (list, tuple)) or not all(
                    isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                    for v in value):
                fail()
            value = [float(v) for v in value]
            if dim is not None and len(value) != dim:
                fail(f"expected {dim} numbers (dim = {dim})")
            return value
        if self.minimum is not None and isinstance(value, (int, float)):
            if value < self.minimum or (self.exclusive_minimum and value == self.minimum):
                fail()
        if self.maximum is not None and isinstance(value, (int, float)) and value > self.maximum:
            fail()
        return value


@dataclass
class Section:
    name: str
    doc: str
    fields: list = field(default_factory=list)   # Field | Section | ListOf


@dataclass
class ListOf:
    name: str
    doc: str
    item: Section
    default: Any = REQUIRED
    min_items: int = 0


def validate_section(section: Section, data, key_prefix: str, dim) -> dict:
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{key_prefix or 'config'}: expected a mapping of keys, got "
                          f"{type(data).__name__} {shown(data)}")
    known = {f.name: f for f in section.fields}
    for key in data:
        if key not in known:
            name = key if isinstance(key, str) and key.isprintable() else shown(key)
            where = f"{key_prefix}.{name}" if key_prefix else name
            raise ConfigError(f"{where}: unknown key; valid keys here: "
                              + ", ".join(sorted(known)))
    out = {}
    for f in section.fields:
        key = f"{key_prefix}.{f.name}" if key_prefix else f.name
        present = f.name in data
        if isinstance(f, Section):
            out[f.name] = validate_section(f, data.get(f.name), key, dim)
        elif isinstance(f, ListOf):
            if not present:
                if f.default is REQUIRED:
                    raise ConfigError(f"{key}: missing; {f.doc}")
                items = f.default
            else:
                items = data[f.name]
            if not isinstance(items, list):
                raise ConfigError(f"{key}: expected a list, got {shown(items)}")
            if len(items) < f.min_items:
                raise ConfigError(f"{key}: needs at least {f.min_items} entries")
            out[f.name] = [validate_section(f.item, item, f"{key}.{i}", dim)
                           for i, item in enumerate(items)]
        else:
            if not present or data[f.name] is None:
                if f.default is REQUIRED:
                    raise ConfigError(f"{key}: missing; expected {f.valid_text()} ({f.doc})")
                out[f.name] = f.default
            else:
                out[f.name] = f.check(data[f.name], key, dim)
    return out


def reference_markdown(root: Section, title: str) -> str:
    """The reference page: one table per section, every key with type, unit, default, meaning."""
    lines = [f"# {title}", "",
             "Generated from `granular/config/spec.py` by `granular config-reference`; "
             "do not edit by hand.", ""]

    def emit(section: Section, prefix: str, list_item: bool = False):
        rows = [f for f in section.fields if isinstance(f, Field)]
        if not list_item and (rows or section.doc):
            lines.extend([f"## `{prefix or 'top level'}`", ""])
            if section.doc:
                lines.extend([section.doc, ""])
        if rows:
            lines.append("| key | type | unit | default | meaning |")
            lines.append("|---|---|---|---|---|")
            for f in rows:
                default = "required" if f.default is REQUIRED else (
                    "null" if f.default is None else repr(f.default).replace("'", "\""))
                lines.append(f"| `{prefix + '.' if prefix else ''}{f.name}` | {f.valid_text()} "
                             f"| {f.unit} | {default} | {f.doc} |")
            lines.append("")
        for f in section.fields:
            child = f"{prefix}.{f.name}" if prefix else f.name
            if isinstance(f, Section):
                emit(f, child)
            elif isinstance(f, ListOf):
                lines.extend([f"## `{child}[]`", "", f.doc + " Each entry:", ""])
                emit(f.item, f"{child}[]", list_item=True)

    emit(root, "")
    return "\n".join(lines).rstrip() + "\n"
