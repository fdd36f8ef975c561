"""A study of one's own: ``fsi study A.toml [B.toml ...] [--vary section.key=v1,v2,...] -o DIR``.

Every case file, with the ``--set`` overrides, once per combination of the ``--vary`` values (a
parameter sweep); each case is named after its file and its values (``a.toml`` with solid.E = 1e7:
``a-E=1e7``), runs in ``DIR/<name>`` as the collagen study's do, and ``DIR/study.toml`` lists them
for ``fsi plot``.
"""

from __future__ import annotations

import hashlib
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
    """``section.key=v1,v2`` -> ("section.key", ["v1", "v2"]), each value once."""
    key, eq, raw = text.partition("=")
    key = ".".join(k.strip() for k in key.split("."))
    if not eq or key.count(".") not in (1, 2) or not all(key.split(".")):
        raise ConfigError(f"--vary {text!r}: expected section.key=value1,value2,... (or section.table.key=..., "
                          f"e.g. solid.params.Jm=5,50)")
    values = _split_values(text, raw)
    def same(v):  # a value as the case takes it: 1e7 and 10000000 alike
        x = cfg.parse_override(f"{key}={v}")[1]
        return repr(float(x) if isinstance(x, (int, float)) and not isinstance(x, bool) else x)

    parsed = [same(v) for v in values]
    twice = sorted({v for v, p in zip(values, parsed) if parsed.count(p) > 1})
    if twice:
        raise ConfigError(f"--vary {text!r}: the same value more than once ({', '.join(twice)})")
    return key, values


def _tag(key: str, value: str) -> str:
    """A value's part of a case name: ``E=1e7`` (quotes dropped, '/' made '_': a folder name; a
    value over 32 characters shortened to its end and a hash of it)."""
    text = value.strip("\"'")
    if len(text) > 32:
        text = f"~{text[-16:]}-{hashlib.sha256(text.encode()).hexdigest()[:8]}"
    return (key.split(".")[-1] + "=" + text).replace("/", "_")


def cases(files, overrides=(), vary=()) -> list[tuple[str, cfg.Case]]:
    """The study's validated cases, each with its file (all checked before any is run)."""
    sweeps = [parse_vary(v) for v in vary]
    keys = [k for k, _ in sweeps]
    if len(set(keys)) < len(keys):
        raise ConfigError(f"--vary: each key once, got {keys}")
    set_keys = {".".join(p.strip() for p in o.split("=", 1)[0].split(".")) for o in overrides}
    if "name" in set_keys:
        raise ConfigError("--set name=...: a study of your own names its cases after their files (and --vary values)")
    both = sorted(set_keys & set(keys))
    if both:
        raise ConfigError(f"{', '.join(both)}: given by --set and by --vary; give it once")
    stems = [Path(f).stem for f in files]
    twice = sorted({s for s in stems if stems.count(s) > 1})
    if twice:
        raise ConfigError(f"case files {', '.join(f for f in files if Path(f).stem in twice)}: a study names its "
                          f"cases after their files, and these share a name; rename one")
    out = []
    for f, stem in zip(files, stems):
        for combo in itertools.product(*(values for _, values in sweeps)):
            name = "-".join([stem] + [_tag(k, v) for k, v in zip(keys, combo)])
            sets = list(overrides) + [f"{k}={v}" for k, v in zip(keys, combo)] + [f"name={cfg._toml_value(name)}"]
            try:
                out.append((f, cfg.load_case(f, sets)))
            except ConfigError as e:  # which file, and which --vary values
                where = "" if repr(str(f)) in str(e) else f"{f}"
                values = ", ".join(f"{k}={v}" for k, v in zip(keys, combo))
                where += f" (--vary {values})" if values else ""
                raise ConfigError(f"{where.strip()}: {e}" if where else str(e)) from None
    names = [c.name for _, c in out]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:  # distinct values whose names agree ('a/x.py' and 'a_x.py')
        raise ConfigError(f"--vary: values that name their cases alike ({', '.join(twice)}); give values that "
                          f"differ in more than '/' against '_' or quotes")
    return out


def check_user_code(study_cases) -> None:
    """Load each file a case names (solid.material, solid.initial: "file.py:name") once, now:
    a broken one is one error before any case runs, not five failed cases (a built-in's
    solid.params are checked with the case)."""
    from fsi.user_code import is_reference

    seen = set()
    for case in study_cases:
        so = case.solid
        for key, value in (("material", so.material), ("initial", so.initial)):
            params = cfg._toml_value(so.params) if key == "material" else ""
            if so.kind != "fe" or not is_reference(value) or (key, value, so.E, so.nu, params) in seen:
                continue
            seen.add((key, value, so.E, so.nu, params))
            if key == "material":
                from fsi.runner import case_material

                case_material(case)
            else:
                from fsi.runner import initial_state

                initial_state(case)


KINDS = ("collagen", "compare-schemes", "cases")


def write_record(outdir, kind, study_cases=()) -> None:
    """DIR/study.toml: the study's kind (``KINDS``) and, for a study of one's own ("cases"), its
    cases' names in order (what fsi plot draws)."""
    names = ", ".join(cfg._toml_value(c.name) for c in study_cases)
    (Path(outdir) / RECORD).write_text(f'kind = "{kind}"\n' + (f"cases = [{names}]\n" if kind == "cases" else ""))


def read_record(outdir) -> tuple[str | None, list[str]]:
    """(kind, case names) of the study in ``outdir`` (kind None: no study.toml, an older fsi's)."""
    f = Path(outdir) / RECORD
    if not f.exists():
        return None, []
    record = tomllib.loads(f.read_text())
    kind, cases_ = record.get("kind"), record.get("cases", [])
    if kind not in KINDS:
        raise ConfigError(f"{f}: kind must be one of {KINDS}, got {kind!r}")
    if kind == "cases" and not (isinstance(cases_, list) and cases_ and all(isinstance(n, str) for n in cases_)):
        raise ConfigError(f"{f}: cases must be a non-empty list of case names, got {cases_!r}")
    return kind, cases_
