"""YAML -> validated config dict (defaults filled in, SI units), with `--set` overrides."""
from __future__ import annotations

import copy
import math
import os
import re
from pathlib import Path

import yaml

from ..model import SPEED_LIMIT
from .schema import ConfigError, shown, validate_section
from .spec import MATERIAL, ROOT

# A config is a few hundred nodes; aliases may repeat a node, but a document whose expansion
# exceeds this is refused before anything walks it (a "billion laughs" bomb is ~10^9).
MAX_EXPANDED_NODES = 100_000
# names become file and directory names: runs/NAME-TIMESTAMP
NAME_PATTERN = re.compile(r"[A-Za-z0-9_-]{1,100}")


class _Loader(yaml.SafeLoader):
    """YAML 1.1 reads 1e-4 (no dot) as a string; users write it as a number, so read it as
    one (YAML 1.2 does). A key given twice is an error, not "the last one wins"."""

    def construct_mapping(self, node, deep=False):
        seen = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            try:
                first = seen.setdefault(key, key_node)
            except TypeError:
                continue   # an unhashable key: construct_mapping itself reports it
            if first is not key_node:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {shown(key)} (first at line "
                    f"{first.start_mark.line + 1})", key_node.start_mark)
        return super().construct_mapping(node, deep)


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
                  |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
                  |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
                  |[-+]?\.(?:inf|Inf|INF)
                  |\.(?:nan|NaN|NAN))$""", re.X),
    list("-+0123456789."))


def _expanded_size(root) -> int:
    """Nodes of the document with every alias expanded, counted without expanding (a node
    reached twice is counted twice); stops as soon as the count passes the cap."""
    sizes, open_nodes = {}, set()

    def size(node):
        key = id(node)
        if key in sizes:
            return sizes[key]
        if key in open_nodes:
            raise ConfigError("the YAML refers to itself through an alias (a recursive "
                              "anchor)")
        open_nodes.add(key)
        total = 1
        if isinstance(node, yaml.SequenceNode):
            for child in node.value:
                total += size(child)
                if total > MAX_EXPANDED_NODES:
                    break
        elif isinstance(node, yaml.MappingNode):
            for key_node, value_node in node.value:
                total += size(key_node) + size(value_node)
                if total > MAX_EXPANDED_NODES:
                    break
        open_nodes.discard(key)
        sizes[key] = total
        return total

    return size(root)


def _load_yaml(text: str):
    loader = _Loader(text)
    try:
        root = loader.get_single_node()
        if root is None:
            return None
        if _expanded_size(root) > MAX_EXPANDED_NODES:
            raise ConfigError(f"the YAML expands (through aliases) to more than "
                              f"{MAX_EXPANDED_NODES} values; a scene config holds a few "
                              f"hundred")
        return loader.construct_document(root)
    finally:
        loader.dispose()


def parse_override(text: str) -> tuple[list, object]:
    """'run.step_size=0.05' -> (['run', 'step_size'], 0.05); the value is read as YAML."""
    if "=" not in text:
        raise ConfigError(f"--set {shown(text)}: expected KEY=VALUE, e.g. run.step_size=0.05")
    key, raw = text.split("=", 1)
    parts = key.strip().split(".")
    if not all(parts):
        raise ConfigError(f"--set {shown(text)}: empty key part")
    path = [int(p) if p.isdigit() else p for p in parts]
    try:
        value = _load_yaml(raw)
    except yaml.YAMLError as error:
        raise ConfigError(f"--set {key}: value {shown(raw)} is not valid YAML "
                          f"({_one_line(error)})") from None
    except ConfigError as error:
        raise ConfigError(f"--set {key}: {error}") from None
    return path, value


def apply_override(data: dict, path: list, value) -> None:
    node = data
    for i, part in enumerate(path[:-1]):
        where = ".".join(map(str, path[: i + 1]))
        if isinstance(node, list):
            if not isinstance(part, int) or part >= len(node):
                raise ConfigError(f"--set {where}: no list entry {part} (the list has {len(node)})")
            node = node[part]
        else:
            if not isinstance(node, dict):
                raise ConfigError(f"--set {where}: not a section")
            node = node.setdefault(part, {})
    last = path[-1]
    if isinstance(node, list):
        if not isinstance(last, int) or last >= len(node):
            raise ConfigError(f"--set {'.'.join(map(str, path))}: no list entry {last}")
    elif not isinstance(node, dict):
        raise ConfigError(f"--set {'.'.join(map(str, path))}: not a section")
    node[last] = value


def _one_line(error: yaml.YAMLError) -> str:
    mark = getattr(error, "problem_mark", None)
    where = f"at line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
    problem = getattr(error, "problem", None) or str(error).splitlines()[0]
    return where + problem


def read_yaml(path: Path) -> dict:
    try:
        text = Path(path).read_bytes().decode("utf-8")
    except OSError as error:
        raise ConfigError(f"cannot read config {path}: {error.strerror}") from None
    except UnicodeDecodeError as error:
        raise ConfigError(f"{path}: not a text (UTF-8) file: byte {error.start} is "
                          f"0x{error.object[error.start]:02x}; a config is YAML text") from None
    try:
        data = _load_yaml(text)
    except yaml.YAMLError as error:
        raise ConfigError(f"{path}: not valid YAML {_one_line(error)}") from None
    except ConfigError as error:
        raise ConfigError(f"{path}: {error}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping of keys at the top, got "
                          f"{type(data).__name__}")
    return data


def load_config(source, overrides=(), name: str | None = None) -> dict:
    """Validated config from a YAML path or a dict, `overrides` as 'a.b=VALUE' strings."""
    if isinstance(source, (str, Path)):
        data = read_yaml(Path(source))
        name = name or Path(source).stem
    else:
        data = copy.deepcopy(source)
    for text in overrides:
        apply_override(data, *parse_override(text))
    dim = data.get("dim")
    if dim not in (2, 3):
        raise ConfigError(f"dim: got {shown(dim)}; expected 2 or 3")
    config = validate_section(ROOT, data, "", dim)
    if config["name"] is None:
        config["name"] = slug(name or "scene")
    elif not NAME_PATTERN.fullmatch(config["name"]):
        raise ConfigError(f"name: got {shown(config['name'])}; expected 1 to 100 letters, "
                          f"digits, - and _ (it names the run directory)")
    base = Path(source).parent if isinstance(source, (str, Path)) else Path.cwd()
    _fill_defaults(config, base)
    _check_consistency(config)
    return config


def slug(text: str) -> str:
    """`text` as a name of NAME_PATTERN: every other character becomes _."""
    return re.sub(r"[^A-Za-z0-9_-]", "_", text)[:100] or "scene"


# Bytes a scene needs, roughly: per body (state, model, neighbour cells, warm start) and per
# constraint row (its 2 x dof non-zeros as value and index, in the assembled matrix, the
# solver's copy, its factorization and the warm start: 4 copies); a dense pack has about
# 3 (2D) / 6 (3D) contacts per body, each with 1 + cone facets rows.
BYTES_PER_BODY = 1024
BYTES_PER_ROW_NONZERO = 12 * 4
CONTACTS_PER_BODY = {2: 3, 3: 6}


def estimated_bytes(config: dict) -> tuple[float, float]:
    """(bytes for the bodies and their contact rows, bytes for the cone's facet table)."""
    dim = config["dim"]
    bodies = sum(group["count"] for group in config["bodies"])
    facets = 2 if dim == 2 else config["run"]["cone_facets"]
    dof = 3 if dim == 2 else 6
    rows = bodies * CONTACTS_PER_BODY[dim] * (1.0 + facets)
    return (bodies * BYTES_PER_BODY + rows * 2 * dof * BYTES_PER_ROW_NONZERO,
            facets * dim * 8.0 * 4)


def physical_memory() -> float:
    try:
        return float(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return math.inf


def _check_memory(config: dict) -> None:
    """Refuses, before anything is allocated, a scene this machine cannot hold, naming the key
    that makes it large."""
    scene_bytes, facet_bytes = estimated_bytes(config)
    total, memory = scene_bytes + facet_bytes, physical_memory()
    if total <= memory:
        return
    modest = {**config, "run": {**config["run"], "cone_facets": 8}}
    if config["dim"] == 3 and sum(estimated_bytes(modest)) <= memory:
        key, value = "run.cone_facets", config["run"]["cone_facets"]
    else:
        index = max(range(len(config["bodies"])), key=lambda i: config["bodies"][i]["count"])
        key, value = f"bodies.{index}.count", config["bodies"][index]["count"]
    raise ConfigError(f"{key}: got {value}; the scene would need about {total / 2**30:.3g} GiB "
                      f"(estimated from the body counts and run.cone_facets), more than this "
                      f"machine's {memory / 2**30:.3g} GiB")


def _check_speeds(config: dict) -> None:
    """Gravity and drive that would take a body past SPEED_LIMIT within the run are refused:
    such a run could only blow up."""
    run, drive = config["run"], config["drive"]
    gravity = config["gravity"]
    if gravity is not None and math.hypot(*gravity) * run["duration"] > SPEED_LIMIT:
        raise ConfigError(f"gravity: got {shown(gravity)}; over run.duration = "
                          f"{run['duration']:g} s it would accelerate a body past the speed of "
                          f"light ({SPEED_LIMIT:.3g} m/s)")
    if drive["kind"] != "none":
        omega = 2 * math.pi * drive["frequency"]
        if drive["amplitude"] is not None:
            key, speed = "amplitude", drive["amplitude"] * omega
        else:
            key, speed = "gamma", drive["gamma"] * 9.81 / omega
        if speed > SPEED_LIMIT:
            raise ConfigError(f"drive.{key}: got {drive[key]:g}; the container would move at "
                              f"{speed:.3g} m/s, faster than light")


def _fill_defaults(config: dict, base: Path) -> None:
    """Defaults that follow from other keys: the default material, a body group's size from
    its radius, a file group's absolute path (relative ones from `base`) and count, a region
    and the domain from the box, the frame interval from the duration. Fills only what it
    can; _check_consistency then says what is still missing or wrong."""
    if config["paper"]["example"] != "none":
        return
    names = [m["name"] for m in config["materials"]]
    if "default" not in names:
        # every key of a material, at its default (mu 0.5, 2500 kg/m^3, ...)
        config["materials"].insert(0, validate_section(MATERIAL, {"name": "default"},
                                                       "materials.default", config["dim"]))
    container = config["container"]
    box = container["kind"] == "box" and container["lower"] is not None \
        and container["upper"] is not None
    for i, group in enumerate(config["bodies"]):
        if group["radius"] is not None:
            group["size"]["distribution"], group["size"]["value"] = "mono", group["radius"]
        if group["kind"] == "file":
            _fill_file_group(group, f"bodies.{i}", config["dim"], base)
        elif group["kind"] == "single":
            group["count"] = 1
        elif box:
            region = group["region"]
            region["lower"] = region["lower"] or container["lower"]
            region["upper"] = region["upper"] or container["upper"]
    run = config["run"]
    domain = run["domain"]
    if box and domain["lower"] is None and domain["upper"] is None:
        size = [u - l for l, u in zip(container["lower"], container["upper"])]
        domain["lower"] = [l - s for l, s in zip(container["lower"], size)]
        domain["upper"] = [u + s for u, s in zip(container["upper"], size)]
    output = config["output"]
    if output["frame_interval"] is None:
        output["frame_interval"] = max(run["duration"] / 100.0, run["step_size"])


def _fill_file_group(group: dict, key: str, dim: int, base: Path) -> None:
    from ..scene.from_file import read_bodies

    source = group["file"]
    if source["path"] is None:
        raise ConfigError(f"{key}.file.path: missing; a file group reads its bodies from it")
    source["path"] = str((base / Path(source["path"]).expanduser()).resolve())
    bodies = read_bodies(source["path"], source["format"], dim, source["frame"], f"{key}.file")
    if bodies.radius is None and group["radius"] is None:
        raise ConfigError(f"{key}.radius: missing; {source['path']!r} has no radius column, "
                          f"so the group's radius must be given")
    if bodies.radius is not None and group["radius"] is not None:
        raise ConfigError(f"{key}.radius: the file {source['path']!r} gives every body's "
                          f"radius; leave {key}.radius out")
    group["count"] = bodies.count


def _check_consistency(config: dict) -> None:
    """Rules that tie keys together (each error names the key to change); reads, never
    fills."""
    if config["paper"]["example"] != "none":
        if config["dim"] != 2 or config["bodies"]:
            raise ConfigError("paper.example: the paper's examples are planar systems of "
                              "their own: set dim: 2 and give no bodies")
        return
    if not config["bodies"]:
        raise ConfigError("bodies: needs at least 1 entry (or set paper.example)")
    names = [m["name"] for m in config["materials"]]
    if len(set(names)) != len(names):
        raise ConfigError(f"materials: names must be unique, got {shown(names)}")

    def known_material(key, value):
        if value not in names:
            raise ConfigError(f"{key}: unknown material {shown(value)}; defined: {shown(names)}")

    for i, pair in enumerate(config["friction_pairs"]):
        known_material(f"friction_pairs.{i}.a", pair["a"])
        known_material(f"friction_pairs.{i}.b", pair["b"])
    known_material("container.material", config["container"]["material"])

    container = config["container"]
    if container["kind"] == "box":
        for corner in ("lower", "upper"):
            if container[corner] is None:
                raise ConfigError(f"container.{corner}: missing; a box needs both corners")
        if any(u <= l for l, u in zip(container["lower"], container["upper"])):
            raise ConfigError(f"container.upper: got {container['upper']}; must exceed "
                              f"container.lower {container['lower']} on every axis")
    elif container["kind"] == "floor" and container["lower"] is None:
        raise ConfigError("container.lower: missing; the floor plane passes through it")

    for i, group in enumerate(config["bodies"]):
        key = f"bodies.{i}"
        known_material(f"{key}.material", group["material"])
        size = group["size"]
        needed = () if group["kind"] == "file" else dict(
            mono=("value",), bi=("small", "large"), uniform=("min", "max"),
            lognormal=("median",))[size["distribution"]]
        for k in needed:
            if size[k] is None:
                raise ConfigError(f"{key}.size.{k}: missing for distribution "
                                  f"{size['distribution']!r} (or give {key}.radius)")
        if size["distribution"] == "uniform" and size["min"] >= size["max"]:
            raise ConfigError(f"{key}.size.max: got {size['max']}; must exceed size.min "
                              f"{size['min']}")
        if group["kind"] == "single":
            if group["position"] is None:
                raise ConfigError(f"{key}.position: missing; a single body needs its centre")
        elif group["kind"] != "file":
            region = group["region"]
            if region["lower"] is None or region["upper"] is None:
                raise ConfigError(f"{key}.region: missing; give lower and upper (there is "
                                  f"no box to default to)")
            if any(u <= l for l, u in zip(region["lower"], region["upper"])):
                raise ConfigError(f"{key}.region.upper: got {region['upper']}; must exceed "
                                  f"region.lower {region['lower']} on every axis")

    drive = config["drive"]
    if drive["kind"] != "none":
        if container["kind"] == "none":
            raise ConfigError("drive.kind: a drive moves the container, but container.kind "
                              "is 'none'")
        if (drive["amplitude"] is None) == (drive["gamma"] is None):
            raise ConfigError("drive.amplitude: give exactly one of drive.amplitude and "
                              "drive.gamma")
    run = config["run"]
    _check_speeds(config)
    _check_memory(config)
    if drive["kind"] != "none" and drive["frequency"] * run["step_size"] > 0.5:
        raise ConfigError(f"drive.frequency: got {drive['frequency']:g} Hz; a period must span "
                          f"at least 2 steps: at most 1 / (2 run.step_size) = "
                          f"{0.5 / run['step_size']:g} Hz")
    if run["cone"] == "exact" and run["solver"]["name"] == "osqp":
        raise ConfigError("run.cone: 'exact' (eq. 18) is a second-order cone; OSQP solves the "
                          "polyhedral one only: set run.solver.name to auto, gauss_seidel, "
                          "dual, clarabel or interior_point")
    if run["duration"] < run["step_size"]:
        raise ConfigError(f"run.duration: got {run['duration']}; must be at least one step "
                          f"(run.step_size = {run['step_size']})")
    if config["settle"]["duration"] >= run["duration"]:
        raise ConfigError(f"settle.duration: got {config['settle']['duration']}; must be "
                          f"shorter than run.duration = {run['duration']}")
    domain = run["domain"]
    if (domain["lower"] is None) != (domain["upper"] is None):
        missing = "lower" if domain["lower"] is None else "upper"
        raise ConfigError(f"run.domain.{missing}: missing; give both corners or neither")
    if domain["lower"] is not None and any(u <= l for l, u in zip(domain["lower"],
                                                                   domain["upper"])):
        raise ConfigError(f"run.domain.upper: got {domain['upper']}; must exceed "
                          f"run.domain.lower {domain['lower']} on every axis")
    output = config["output"]
    if output["frame_interval"] < run["step_size"]:
        raise ConfigError(f"output.frame_interval: got {output['frame_interval']}; must be at "
                          f"least run.step_size = {run['step_size']}")
