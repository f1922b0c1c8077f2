"""YAML -> validated config dict (defaults filled in, SI units), with `--set` overrides."""
from __future__ import annotations

import copy
import re
from pathlib import Path

import yaml

from .schema import ConfigError, validate_section
from .spec import MATERIAL, ROOT


class _Loader(yaml.SafeLoader):
    """YAML 1.1 reads 1e-4 (no dot) as a string; users write it as a number, so read it as
    one (YAML 1.2 does)."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
                  |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
                  |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
                  |[-+]?\.(?:inf|Inf|INF)
                  |\.(?:nan|NaN|NAN))$""", re.X),
    list("-+0123456789."))


def _load_yaml(text: str):
    return yaml.load(text, Loader=_Loader)


def parse_override(text: str) -> tuple[list, object]:
    """'run.step_size=0.05' -> (['run', 'step_size'], 0.05); the value is read as YAML."""
    if "=" not in text:
        raise ConfigError(f"--set {text!r}: expected KEY=VALUE, e.g. run.step_size=0.05")
    key, raw = text.split("=", 1)
    parts = key.strip().split(".")
    if not all(parts):
        raise ConfigError(f"--set {text!r}: empty key part")
    path = [int(p) if p.isdigit() else p for p in parts]
    try:
        value = _load_yaml(raw)
    except yaml.YAMLError as error:
        raise ConfigError(f"--set {key}: value {raw!r} is not valid YAML ({error})") from None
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


def read_yaml(path: Path) -> dict:
    try:
        text = Path(path).read_text()
    except OSError as error:
        raise ConfigError(f"cannot read config {path}: {error.strerror}") from None
    try:
        data = _load_yaml(text)
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(error, "problem", None) or str(error).splitlines()[0]
        raise ConfigError(f"{path}: not valid YAML{where}: {problem}") from None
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
        raise ConfigError(f"dim: got {dim!r}; expected 2 or 3")
    config = validate_section(ROOT, data, "", dim)
    config["name"] = config["name"] or name or "scene"
    _fill_defaults(config)
    _check_consistency(config)
    return config


def _fill_defaults(config: dict) -> None:
    """Defaults that follow from other keys: the default material, a body group's size from
    its radius, a region and the domain from the box, the frame interval from the duration.
    Fills only what it can; _check_consistency then says what is still missing or wrong."""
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
    for group in config["bodies"]:
        if group["radius"] is not None:
            group["size"]["distribution"], group["size"]["value"] = "mono", group["radius"]
        if group["kind"] == "single":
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
        raise ConfigError(f"materials: names must be unique, got {names}")

    def known_material(key, value):
        if value not in names:
            raise ConfigError(f"{key}: unknown material {value!r}; defined: {names}")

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
        needed = dict(mono=("value",), bi=("small", "large"), uniform=("min", "max"),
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
        else:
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
