"""The object catalogue: which classes exist, and the instances ("twins") of each.

The built-in catalogue is ``catalogue.yaml`` next to this module (its header documents
the format). A user catalogue in the same format extends it (or replaces it, with
``extends: none``); asset paths in a user file are resolved relative to that file.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any, Iterable

from objm.errors import ConfigError, DataError
from objm.io.strict_yaml import load_yaml_text

__all__ = [
    "ObjectInstance",
    "ObjectClass",
    "Catalogue",
    "BUILTIN_CATALOGUE",
    "load_catalogue",
]

#: The shipped catalogue file.
BUILTIN_CATALOGUE = Path(__file__).with_name("catalogue.yaml")

_PYBULLET_DATA = "pybullet_data:"
_CLASS_KEYS = {"description", "instances"}
_INSTANCE_KEYS = {"asset", "colour", "rgba", "texture", "scale", "rpy", "mass"}
_ASSET_SUFFIXES = (".urdf", ".obj")


@dataclass(frozen=True)
class ObjectInstance:
    """One physical object (one instance of a class).

    Attributes:
        id: globally unique id, ``"<class>/<name>"``.
        label: the class name (semantic label).
        name: the instance's name within its class.
        asset: resolved path of the ``.urdf`` or ``.obj`` file.
        asset_ref: the asset as written in the YAML (machine-independent).
        digest: sha256 prefix of the asset file's bytes (with ``asset_ref`` it identifies
            the asset in cache keys and problem seeds, whatever folder it lives in).
        colour: dominant colour in words, or ``None``.
        rgba: colour applied to every visual shape, or ``None`` to keep the asset's.
        texture: ``"keep"``, ``"none"`` or a resolved image path.
        texture_ref: the texture as written (``"keep"``, ``"none"`` or the path as written).
        scale: uniform scale.
        rpy: base rotation in degrees (roll, pitch, yaw) that makes the object upright.
        mass: kg, for OBJ meshes.
    """

    id: str
    label: str
    name: str
    asset: Path
    asset_ref: str
    digest: str
    colour: str | None = None
    rgba: tuple[float, float, float, float] | None = None
    texture: str | Path = "keep"
    texture_ref: str = "keep"
    scale: float = 1.0
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mass: float = 0.1

    @property
    def kind(self) -> str:
        """``"urdf"`` or ``"obj"``."""
        return self.asset.suffix.lower().lstrip(".")

    def signature(self) -> dict[str, Any]:
        """Everything that decides how this instance looks, as plain data (for hashing)."""
        return {
            "id": self.id,
            "asset": self.asset_ref,
            "digest": self.digest,
            "rgba": list(self.rgba) if self.rgba else None,
            "texture": self.texture_ref,
            "texture_digest": _digest(Path(self.texture)) if isinstance(self.texture, Path) else None,
            "scale": self.scale,
            "rpy": list(self.rpy),
            "mass": self.mass,
        }


@dataclass(frozen=True)
class ObjectClass:
    """A semantic class and its instances.

    Attributes:
        name: the class name (the label matchers must recover).
        instances: its instances, in catalogue order.
        description: a short phrase describing it, or ``""``.
    """

    name: str
    instances: tuple[ObjectInstance, ...]
    description: str = ""


@dataclass(frozen=True)
class Catalogue:
    """An ordered collection of object classes.

    Attributes:
        classes: the classes, in order (built-in first, then a user file's new ones).
        sources: the YAML files it was read from.
    """

    classes: tuple[ObjectClass, ...]
    sources: tuple[Path, ...] = ()

    @property
    def names(self) -> list[str]:
        """All class names, in catalogue order."""
        return [c.name for c in self.classes]

    def __len__(self) -> int:
        return len(self.classes)

    def __getitem__(self, name: str) -> ObjectClass:
        for c in self.classes:
            if c.name == name:
                return c
        raise KeyError(name)

    def instance(self, instance_id: str) -> ObjectInstance:
        """The instance with this id (``"<class>/<name>"``)."""
        try:
            return self._by_id[instance_id]
        except KeyError:
            raise KeyError(f"no instance {instance_id!r} in the catalogue") from None

    @property
    def instances(self) -> list[ObjectInstance]:
        """Every instance of every class, in catalogue order."""
        return [i for c in self.classes for i in c.instances]

    @cached_property
    def _by_id(self) -> dict[str, ObjectInstance]:
        return {i.id: i for i in self.instances}

    @cached_property
    def fingerprint(self) -> str:
        """sha256 hex of the catalogue's content (classes, order, instances, asset bytes)."""
        data = [[c.name, [i.signature() for i in c.instances]] for c in self.classes]
        return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()


def load_catalogue(path: str | Path | None = None) -> Catalogue:
    """Read the built-in catalogue, optionally extended (or replaced) by a user file.

    Args:
        path: a user catalogue YAML, or ``None`` for the built-in one alone.

    Returns:
        The merged :class:`Catalogue`.

    Raises:
        ConfigError: if a file is missing or malformed, or an asset cannot be found.
    """
    builtin = _read(BUILTIN_CATALOGUE, {})
    if path is None:
        return _build(builtin["classes"], (BUILTIN_CATALOGUE,))
    user_path = Path(path).expanduser()
    user = _read(user_path, builtin["palette"])
    extends = user.get("extends", "builtin")
    if extends not in ("builtin", "none"):
        raise ConfigError(f"catalogue {user_path}: extends must be 'builtin' or 'none', got {extends!r}")
    if extends == "none":
        return _build(user["classes"], (user_path.resolve(),))
    merged: dict[str, dict[str, Any]] = {name: dict(spec) for name, spec in builtin["classes"].items()}
    for name, spec in user["classes"].items():
        if name in merged:
            base = merged[name]
            insts = dict(base["instances"])
            insts.update(spec["instances"])  # same name: the user's replaces the built-in one
            merged[name] = {**base, **{k: v for k, v in spec.items() if k != "instances"}, "instances": insts}
        else:
            merged[name] = spec
    return _build(merged, (BUILTIN_CATALOGUE, user_path.resolve()))


# ------------------------------------------------------------------ internals
def _read(path: Path, base_palette: dict[str, tuple[float, ...]]) -> dict[str, Any]:
    """Parse and shape-check one catalogue file; resolve its paths relative to it.

    ``base_palette`` holds colour names the file may use besides its own ``palette``.
    """
    if not path.is_file():
        raise ConfigError(f"catalogue file {path} does not exist; pass the path of a catalogue YAML")
    try:  # a duplicate key is an error (file, key, both lines), never "last one wins"
        data = load_yaml_text(path.read_text(encoding="utf-8-sig"), f"catalogue {path}")
    except DataError as exc:
        raise ConfigError(exc.message) from None
    if not isinstance(data, dict):
        raise ConfigError(f"catalogue {path}: expected a mapping with 'version' and 'classes'")
    unknown = set(data) - {"version", "extends", "palette", "classes"}
    if unknown:
        raise ConfigError(
            f"catalogue {path}: unknown top-level key(s) {sorted(unknown)}; valid: version, extends, palette, classes"
        )
    if data.get("version") != 1:
        raise ConfigError(f"catalogue {path}: version must be 1, got {data.get('version')!r}")
    palette = dict(base_palette)
    raw_palette = data.get("palette") or {}
    if not isinstance(raw_palette, dict):
        raise ConfigError(f"catalogue {path}: 'palette' must map colour names to [r, g, b] or [r, g, b, a]")
    for name, value in raw_palette.items():
        palette[str(name)] = _rgba(value, f"catalogue {path}, palette colour {name!r}", {})
    classes = data.get("classes")
    if not isinstance(classes, dict) or not classes:
        raise ConfigError(f"catalogue {path}: 'classes' must be a non-empty mapping of class name -> class")
    out: dict[str, dict[str, Any]] = {}
    for cname, cspec in classes.items():
        where = f"catalogue {path}, class {cname!r}"
        if not isinstance(cname, str) or not cname or "/" in cname:
            raise ConfigError(f"{where}: class names must be non-empty strings without '/'")
        if not isinstance(cspec, dict) or not isinstance(cspec.get("instances"), dict) or not cspec["instances"]:
            raise ConfigError(f"{where}: needs 'instances', a non-empty mapping of instance name -> instance")
        bad = set(cspec) - _CLASS_KEYS
        if bad:
            raise ConfigError(f"{where}: unknown key(s) {sorted(bad)}; valid: {sorted(_CLASS_KEYS)}")
        insts = {}
        for iname, ispec in cspec["instances"].items():
            insts[str(iname)] = _resolve_instance(path, cname, str(iname), ispec, palette)
        out[cname] = {"description": str(cspec.get("description", "")), "instances": insts}
    return {"extends": data.get("extends", "builtin"), "palette": palette, "classes": out}


def _rgba(value: Any, where: str, palette: dict[str, tuple[float, ...]]) -> tuple[float, float, float, float]:
    """An RGBA tuple from a list of 3-4 numbers in [0, 1] or a palette colour name."""
    if isinstance(value, str):
        if value not in palette:
            raise ConfigError(f"{where}: rgba {value!r} is not a palette colour; use one of {sorted(palette)} or [r, g, b]")
        return palette[value]  # type: ignore[return-value]
    if not isinstance(value, (list, tuple)) or len(value) not in (3, 4):
        raise ConfigError(f"{where}: rgba must be 3 or 4 numbers in [0, 1] or a palette colour name, got {value!r}")
    try:
        rgba = tuple(float(x) for x in value) + ((1.0,) if len(value) == 3 else ())
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: rgba must be numbers in [0, 1], got {value!r}") from None
    if not all(0.0 <= x <= 1.0 for x in rgba):
        raise ConfigError(f"{where}: rgba values must be in [0, 1], got {list(value)}")
    return rgba  # type: ignore[return-value]


def _resolve_instance(
    path: Path, cname: str, iname: str, spec: Any, palette: dict[str, tuple[float, ...]]
) -> dict[str, Any]:
    where = f"catalogue {path}, instance {cname}/{iname}"
    if "/" in iname or not iname:
        raise ConfigError(f"{where}: instance names must be non-empty strings without '/'")
    if not isinstance(spec, dict) or "asset" not in spec:
        raise ConfigError(f"{where}: needs an 'asset' (a .urdf or .obj path)")
    bad = set(spec) - _INSTANCE_KEYS
    if bad:
        raise ConfigError(f"{where}: unknown key(s) {sorted(bad)}; valid: {sorted(_INSTANCE_KEYS)}")
    ref = str(spec["asset"])
    asset = _resolve_path(ref, path.parent)
    if asset.suffix.lower() not in _ASSET_SUFFIXES:
        raise ConfigError(f"{where}: asset {ref!r} must be a .urdf or .obj file")
    if not asset.is_file():
        raise ConfigError(f"{where}: asset {ref!r} not found (looked at {asset})")
    rgba = spec.get("rgba")
    if rgba is not None:
        rgba = _rgba(rgba, where, palette)
    tex_ref = str(spec.get("texture", "keep"))
    texture: str | Path = tex_ref
    if tex_ref not in ("keep", "none"):
        texture = _resolve_path(tex_ref, path.parent)
        if not texture.is_file():
            raise ConfigError(f"{where}: texture {tex_ref!r} not found (looked at {texture}); or use keep / none")
    scale = spec.get("scale", 1.0)
    if not isinstance(scale, (int, float)) or scale <= 0:
        raise ConfigError(f"{where}: scale must be a positive number, got {scale!r}")
    rpy = spec.get("rpy", [0, 0, 0])
    if not isinstance(rpy, (list, tuple)) or len(rpy) != 3:
        raise ConfigError(f"{where}: rpy must be three angles in degrees, got {rpy!r}")
    mass = spec.get("mass", 0.1)
    if not isinstance(mass, (int, float)) or mass < 0:
        raise ConfigError(f"{where}: mass must be a number >= 0 (kg), got {mass!r}")
    colour = spec.get("colour")
    return {
        "asset": asset,
        "asset_ref": ref,
        "colour": None if colour is None else str(colour),
        "rgba": rgba,
        "texture": texture,
        "texture_ref": tex_ref,
        "scale": float(scale),
        "rpy": tuple(float(x) for x in rpy),
        "mass": float(mass),
    }


def _resolve_path(ref: str, base: Path) -> Path:
    if ref.startswith(_PYBULLET_DATA):
        import pybullet_data

        return Path(pybullet_data.getDataPath()) / ref[len(_PYBULLET_DATA) :]
    p = Path(ref).expanduser()
    return p if p.is_absolute() else (base / p).resolve()


def _build(classes: dict[str, dict[str, Any]], sources: Iterable[Path]) -> Catalogue:
    built = []
    for cname, cspec in classes.items():
        insts = tuple(
            ObjectInstance(id=f"{cname}/{iname}", label=cname, name=iname, digest=_digest(spec["asset"]), **spec)
            for iname, spec in cspec["instances"].items()
        )
        built.append(ObjectClass(name=cname, instances=insts, description=cspec.get("description", "")))
    return Catalogue(classes=tuple(built), sources=tuple(sources))


_DIGESTS: dict[Path, str] = {}


def _digest(path: Path) -> str:
    # Hashing file bytes (not paths) keeps cache keys and problem seeds the same on every
    # machine, wherever pybullet_data or the user's assets are installed.
    if path not in _DIGESTS:
        _DIGESTS[path] = hashlib.sha256(path.read_bytes()).hexdigest()[:16]
    return _DIGESTS[path]
