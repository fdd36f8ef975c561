"""A study of one's own: ``fsi study A.toml [B.toml ...] [--vary section.key=v1,v2,...] -o DIR``.

Every case file, with the ``--set`` overrides, once per combination of the ``--vary`` values (a
parameter sweep); each case is named after its file's case and its values (``I-E=1e7``), runs in
``DIR/<name>`` as the collagen study's do, and ``DIR/study.toml`` lists them for ``fsi plot``.
"""

from __future__ import annotations

import itertools
import tomllib
from pathlib import Path

from fsi import config as cfg
from fsi.errors import ConfigError

RECORD = "study.toml"


def _split_values(text: str, raw: str) -> list[str]:
    """``v1,v2,...`` at the commas outside brackets (a value may be an array: [0.5,0.5])."""
    values, depth, start = [], 0, 0
    for i, c in enumerate(raw + ","):
        depth += (c in "[{") - (c in "]}")
        if c == "," and depth == 0:
            values.append(raw[start:i].strip())
            start = i + 1
    if not raw.strip() or any(not v for v in values):
        raise ConfigError(f"--vary {text!r}: expected section.key=value1,value2,... (no empty value)")
    return values


def parse_vary(text: str) -> tuple[str, list[str]]:
    """``section.key=v1,v2`` -> ("section.key", ["v1", "v2"])."""
    key, eq, raw = text.partition("=")
    key = ".".join(k.strip() for k in key.split("."))
    if not eq or key.count(".") != 1 or not all(key.split(".")):
        raise ConfigError(f"--vary {text!r}: expected section.key=value1,value2,...")
    return key, _split_values(text, raw)


def cases(files, overrides=(), vary=()) -> list[cfg.Case]:
    """The study's validated cases (all checked before any is run)."""
    sweeps = [parse_vary(v) for v in vary]
    keys = [k for k, _ in sweeps]
    if len(set(keys)) < len(keys):
        raise ConfigError(f"--vary: each key once, got {keys}")
    out = []
    for f in files:
        for combo in itertools.product(*(values for _, values in sweeps)):
            sets = [f"{k}={v}" for k, v in zip(keys, combo)]
            case = cfg.load_case(f, list(overrides) + sets)
            if sets:  # the name says the values (a folder name: no '/')
                tag = "-".join(f"{k.split('.')[1]}={v}" for k, v in zip(keys, combo)).replace("/", "_")
                case = cfg.case_from_dict({**cfg.case_to_dict(case), "name": f"{case.name}-{tag}"})
            out.append(case)
    return out


def write_record(outdir, study_cases) -> None:
    """DIR/study.toml: the cases' names, in order (what fsi plot draws)."""
    names = ", ".join(cfg._toml_value(c.name) for c in study_cases)
    (Path(outdir) / RECORD).write_text(f'kind = "cases"\ncases = [{names}]\n')


def names(outdir) -> list[str] | None:
    """The case names of the study in ``outdir`` (None: not a study of one's own)."""
    f = Path(outdir) / RECORD
    if not f.exists():
        return None
    record = tomllib.loads(f.read_text())
    return [str(n) for n in record.get("cases", [])]
