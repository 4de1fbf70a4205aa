"""Calibration files: a fitted "no match" for one matcher (``objm calibrate``, ``assigner.calibration=FILE``).

A calibration file is strict YAML (:mod:`objm.io.strict_yaml`) that ``objm calibrate``
writes and ``assigner.calibration=cal.yaml`` reads::

    format: objm-calibration/1
    matcher:                       # what it was fitted for: checked against a run's matcher
      name: colour_hist
      weights: none                # the weights identity (model-backed matchers)
      config: {hue_bins: 30, pixels: crop, saturation_bins: 32}
      hash: 0123456789abcdef       # of name, weights and config
    assigner: {name: hungarian, config: {}}
    normalise: zscore              # none | zscore | softmax (objm.method.assignment)
    temperature: 1.0               # the softmax's T
    threshold: 1.234               # null: no threshold
    fit: {seed: 0, n_problems: 200, f1: 0.91, precision: 0.95, recall: 0.88}
    held_out: {seed: 1, n_problems: 200, f1: 0.90, f1_uncalibrated: 0.81, ...}
    dataset: {...}                 # what it was fitted on (information only)

The matcher's identity leaves out the options that do not change its scores (device,
batch size, workers, the embedding cache, the weights *path*: the weights identity stands
for the weights themselves), so a calibration fitted on a CPU serves a GPU run.
"""

from __future__ import annotations

import hashlib
import json
import math
import numbers
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from objm.errors import ConfigError, DataError
from objm.io.atomic import atomic_write_text
from objm.io.strict_yaml import load_yaml_text
from objm.method.assignment import NORMALISATIONS

__all__ = ["CALIBRATION_FORMAT", "NEUTRAL_MATCHER_KEYS", "ASSIGNER_CALIBRATED_KEYS", "Calibration",
           "matcher_identity", "assigner_identity", "read_calibration", "write_calibration", "verify_calibration",
           "calibration_digest", "config_calibration"]

CALIBRATION_FORMAT = "objm-calibration/1"
#: Matcher options that do not change S (left out of the identity a calibration is checked against).
NEUTRAL_MATCHER_KEYS = ("_name_", "device", "batch_size", "num_workers", "cache", "weights", "show_progress")
#: Assigner options a calibration sets (left out of the assigner identity).
ASSIGNER_CALIBRATED_KEYS = ("_name_", "threshold", "normalise", "temperature", "calibration", "calibration_blake2b")


def _digest(value: Any) -> str:
    text = json.dumps(value, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


def matcher_identity(name: str, config: dict[str, Any], weights: str) -> dict[str, Any]:
    """What a calibration is fitted for: the matcher's name, weights and score-deciding options.

    Args:
        name: the matcher's registered name.
        config: its resolved config node (``_name_`` and :data:`NEUTRAL_MATCHER_KEYS` are dropped).
        weights: its weights identity (``none`` for model-free matchers).

    Returns:
        ``{name, weights, config, hash}``, plain data.
    """
    kept = {str(k): v for k, v in sorted(config.items()) if k not in NEUTRAL_MATCHER_KEYS}
    body = {"name": str(name), "weights": str(weights), "config": kept}
    return {**body, "hash": _digest(body)}


def assigner_identity(name: str, config: dict[str, Any]) -> dict[str, Any]:
    """The assigner a calibration is fitted with: its name and its options other than those fitted."""
    return {"name": str(name), "config": {str(k): v for k, v in sorted(config.items())
                                          if k not in ASSIGNER_CALIBRATED_KEYS}}


def calibration_digest(data: bytes) -> str:
    """blake2b (64-byte digest, 128 hex digits) of a calibration file's bytes, as ``results.json`` records it."""
    return hashlib.blake2b(data).hexdigest()


@dataclass(frozen=True)
class Calibration:
    """A calibration file, read and checked.

    Attributes:
        path: where it was read from.
        blake2b: :func:`calibration_digest` of its bytes.
        matcher: :func:`matcher_identity` of the matcher it was fitted for.
        assigner: :func:`assigner_identity` of the assigner it was fitted with.
        normalise, temperature, threshold: what the assigner applies.
        fit, held_out, dataset: the figures and the data of the fit (information).
    """

    path: Path
    blake2b: str
    matcher: dict[str, Any]
    assigner: dict[str, Any]
    normalise: str
    temperature: float
    threshold: float | None
    fit: dict[str, Any] = field(default_factory=dict)
    held_out: dict[str, Any] = field(default_factory=dict)
    dataset: dict[str, Any] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        """What ``results.json`` records of it (``calibration``)."""
        return {"path": str(self.path), "blake2b": self.blake2b, "matcher": self.matcher.get("name"),
                "normalise": self.normalise, "temperature": self.temperature, "threshold": self.threshold,
                "fit_f1": self.fit.get("f1"), "held_out_f1": self.held_out.get("f1")}


def _bad(path: Path, what: str) -> DataError:
    return DataError(f"calibration file {path}: {what}",
                     hint="write it again with objm calibrate matcher=… dataset=… --out FILE")


def _number(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)


def read_calibration(path: str | os.PathLike) -> Calibration:
    """Read and check a calibration file.

    Raises:
        DataError: in one line, naming the file and what is wrong (missing, not strict YAML,
            another format, a field missing or of the wrong type).
    """
    path = Path(path).expanduser()
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise DataError(f"calibration file {path} not found",
                        hint="write one with objm calibrate matcher=… dataset=… --out FILE") from None
    except OSError as exc:
        raise DataError(f"calibration file {path}: cannot read ({exc.strerror})") from None
    try:
        doc = load_yaml_text(data.decode("utf-8-sig"), str(path))
    except UnicodeDecodeError:
        raise _bad(path, "not UTF-8 text") from None
    if not isinstance(doc, dict):
        raise _bad(path, "not a mapping")
    if doc.get("format") != CALIBRATION_FORMAT:
        raise _bad(path, f"format is {doc.get('format')!r}, expected {CALIBRATION_FORMAT!r}")
    matcher, assigner = doc.get("matcher"), doc.get("assigner")
    if not isinstance(matcher, dict) or not isinstance(matcher.get("name"), str) \
            or not isinstance(matcher.get("config"), dict) or not isinstance(matcher.get("hash"), str):
        raise _bad(path, "matcher must hold name, weights, config and hash")
    expected = matcher_identity(matcher["name"], matcher["config"], str(matcher.get("weights")))
    if expected["hash"] != matcher["hash"]:
        raise _bad(path, "its matcher hash does not match its matcher name, weights and config (edited?)")
    if not isinstance(assigner, dict) or not isinstance(assigner.get("name"), str) \
            or not isinstance(assigner.get("config", {}), dict):
        raise _bad(path, "assigner must hold name and config")
    normalise, temperature, threshold = doc.get("normalise"), doc.get("temperature"), doc.get("threshold")
    if normalise not in NORMALISATIONS:
        raise _bad(path, f"normalise must be one of {', '.join(NORMALISATIONS)}, got {normalise!r}")
    if not _number(temperature) or temperature <= 0:
        raise _bad(path, f"temperature must be a finite number > 0, got {temperature!r}")
    if threshold is not None and not _number(threshold):
        raise _bad(path, f"threshold must be a finite number or null, got {threshold!r}")
    info = {k: doc.get(k) if isinstance(doc.get(k), dict) else {} for k in ("fit", "held_out", "dataset")}
    return Calibration(path=path, blake2b=calibration_digest(data), matcher=matcher,
                       assigner={"name": assigner["name"], "config": dict(assigner.get("config") or {})},
                       normalise=str(normalise), temperature=float(temperature),
                       threshold=None if threshold is None else float(threshold), **info)


def write_calibration(path: str | os.PathLike, content: dict[str, Any]) -> bytes:
    """Write a calibration file atomically (``format`` first, then ``content``); returns its bytes."""
    path = Path(path)
    doc = {"format": CALIBRATION_FORMAT, **{k: v for k, v in content.items() if k != "format"}}
    text = ("# objm calibration: use it with assigner.calibration=" + path.name + "\n"
            + yaml.safe_dump(doc, sort_keys=False, allow_unicode=True))
    if path.parent != Path(""):
        path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, text)
    return text.encode("utf-8")


def _differences(fitted: dict[str, Any], run: dict[str, Any]) -> str:
    parts = [f"name {fitted.get('name')} vs {run['name']}"] if fitted.get("name") != run["name"] else []
    if str(fitted.get("weights")) != run["weights"]:
        parts.append(f"weights {fitted.get('weights')} vs {run['weights']}")
    a, b = fitted.get("config") or {}, run["config"]
    for key in sorted(set(a) | set(b)):
        if a.get(key, "<absent>") != b.get(key, "<absent>"):
            parts.append(f"{key}: {a.get(key, '<absent>')} vs {b.get(key, '<absent>')}")
    return "; ".join(parts[:3]) + (f"; … {len(parts) - 3} more" if len(parts) > 3 else "")


def verify_calibration(calibration: Calibration, matcher: dict[str, Any], assigner: dict[str, Any]) -> None:
    """Refuse a calibration fitted for another matcher or assigner than the run's.

    Args:
        calibration: from :func:`read_calibration`.
        matcher: the run's :func:`matcher_identity`.
        assigner: the run's :func:`assigner_identity`.

    Raises:
        ConfigError: one line naming the file, what differs (fitted vs this run) and the fix.
    """
    fix = f"calibrate this matcher: objm calibrate matcher={matcher['name']} … --out FILE"
    if calibration.matcher.get("hash") != matcher["hash"]:
        raise ConfigError(f"assigner.calibration={calibration.path} was fitted for another matcher "
                          f"({_differences(calibration.matcher, matcher)} (file vs this run))", hint=fix)
    if calibration.assigner != assigner:
        raise ConfigError(f"assigner.calibration={calibration.path} was fitted with assigner "
                          f"{_assigner_text(calibration.assigner)}, this run uses {_assigner_text(assigner)}",
                          hint=f"use assigner={calibration.assigner['name']}, or {fix}")


def _assigner_text(identity: dict[str, Any]) -> str:
    options = ", ".join(f"{k}={v}" for k, v in (identity.get("config") or {}).items())
    return f"{identity['name']} ({options})" if options else str(identity["name"])


def config_calibration(resolved: dict[str, Any]) -> Calibration | None:
    """The calibration file a resolved run config names (``assigner.calibration``), read and checked.

    Its blake2b (the first 16 hex digits) is folded into the config (``assigner.calibration_blake2b``),
    so that the config hash sealing a run's resume state covers the file's content, not only its
    path: a run resumed with an edited or another file of that name is "another config".

    Args:
        resolved: the resolved config (plain data); changed in place.

    Returns:
        The :class:`Calibration`, or None when the config names none.

    Raises:
        DataError: the file is missing or invalid.
    """
    node = resolved.get("assigner")
    if not isinstance(node, dict) or node.get("calibration") is None:
        return None
    calibration = read_calibration(str(node["calibration"]))
    node["calibration_blake2b"] = calibration.blake2b[:16]  # the whole digest is in results.json
    return calibration
