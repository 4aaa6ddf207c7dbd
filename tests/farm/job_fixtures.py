"""Job documents generated from the spec: ``python tests/farm/job_fixtures.py`` writes
baker-worker/tests/fixtures/jobs/*.json from the job document's JSON schema in
services/openapi.yaml (``LeasePublic.job``), so the C++ worker's reader is tested on what the
spec allows, not on what someone remembered to write (tests/farm/test_job_fixtures.py fails if
the files are out of date).

The documents are built from the schema alone: a key's value is its ``examples[0]``, else its
``const``, first ``enum`` value or ``minimum``; an array has ``max(minItems, 1)`` items.  Made:

- ``<product>-required.json``: every object with its required keys only, for each product;
- ``<product>-all-optional.json``: every optional key present too;
- ``<key>-<value>.json``: ``all-optional`` with one enum value (or one branch of a ``oneOf``,
  e.g. ``type-envmap.json`` for the sky) chosen, for every enum and every branch in the schema.

- ``invalid_<field>-<what>.json``: a valid document with one constraint of the schema broken
  (an enum value outside it, a number past a bound, a bad hash, an array of the wrong length):
  the worker's reader must refuse each, naming the field.

``expected.json`` says what each valid document must parse to (the worker's defaults applied to the
keys left out: docs/job-format.md), for the worker's own test of its reader.
"""

from __future__ import annotations

import copy
import json
import sys
from pathlib import Path
from typing import Any

import yaml

REPO = Path(__file__).resolve().parents[2]
SPEC = REPO / "services" / "openapi.yaml"
OUT = REPO / "baker-worker" / "tests" / "fixtures" / "jobs"


class _Builder:
    def __init__(self, spec: dict[str, Any]):
        self.schemas = spec["components"]["schemas"]

    def resolve(self, schema: dict[str, Any]) -> dict[str, Any]:
        while "$ref" in schema:
            schema = {**self.schemas[schema["$ref"].rsplit("/", 1)[1]],
                      **{k: v for k, v in schema.items() if k != "$ref"}}
        return schema

    def branches(self, schema: dict[str, Any]) -> list[tuple[str, dict[str, Any]]]:
        """A oneOf's branches, each named by its discriminator's value."""
        prop = schema.get("discriminator", {}).get("propertyName")
        out = []
        for b in schema["oneOf"]:
            r = self.resolve(b)
            out.append((str(r["properties"][prop]["const"]) if prop else r.get("title", ""), r))
        return out

    def build(self, schema: dict[str, Any], optional: bool, choose: dict[str, Any], path: str = "") -> Any:
        schema = self.resolve(schema)
        if "oneOf" in schema:
            named = dict(self.branches(schema))
            name = choose.get(path, next(iter(named)))
            return self.build(named[name], optional, {k: v for k, v in choose.items() if k != path}, path)
        if path in choose:
            return choose[path]
        if "examples" in schema:
            return copy.deepcopy(schema["examples"][0])
        if "const" in schema:
            return schema["const"]
        if "enum" in schema:
            return schema["enum"][0]
        kind = schema.get("type")
        if kind == "object":
            required = set(schema.get("required", ()))
            return {k: self.build(s, optional, choose, f"{path}.{k}") for k, s in schema.get("properties", {}).items()
                    if optional or k in required}
        if kind == "array":
            return [self.build(schema["items"], optional, choose, f"{path}[]")
                    for _ in range(max(schema.get("minItems", 1), 1))]
        if kind in ("integer", "number"):
            lo = schema.get("minimum", schema.get("exclusiveMinimum", 0))
            v = lo + (1 if "exclusiveMinimum" in schema else 0)
            return int(v) if kind == "integer" else float(v)
        if kind == "boolean":
            return False
        if kind == "string":
            return "x" * max(schema.get("minLength", 1), 1)
        raise ValueError(f"{path or 'job'}: no value for schema {schema}")

    def choices(self, schema: dict[str, Any], path: str = "", seen: tuple[str, ...] = ()) -> list[tuple[str, str, Any]]:
        """Every (path, name, value) an enum or a oneOf offers, walking all optional keys."""
        ref = schema.get("$ref", "")
        if ref in seen:
            return []
        seen = seen + (ref,) if ref else seen
        schema = self.resolve(schema)
        out: list[tuple[str, str, Any]] = []
        if "oneOf" in schema:
            for name, b in self.branches(schema):
                out.append((path, name, name))
                out += self.choices(b, path, seen)
            return out
        if "enum" in schema and len(schema["enum"]) > 1:
            out += [(path, str(v), v) for v in schema["enum"]]
        for k, s in schema.get("properties", {}).items():
            out += self.choices(s, f"{path}.{k}", seen)
        if schema.get("type") == "array":
            out += self.choices(schema["items"], f"{path}[]", seen)
        return out


Path_ = tuple[str | int, ...]


def _breakages(b: _Builder, schema: dict[str, Any], doc: Any, at: Path_ = ()) -> list[tuple[Path_, str, Any]]:
    """Every (place, what, value) that breaks one constraint the schema puts on ``doc``'s
    values: an enum or const value outside it, a number just past a bound, a hash that is not
    one, an array of the wrong length.  (Missing and unknown keys are left out: the reader
    defaults some keys the spec requires, and ignores keys it does not know.)"""
    schema = b.resolve(schema)
    if "oneOf" in schema:  # the branch ``doc`` is
        prop = schema["discriminator"]["propertyName"]
        out = [(at + (prop,), "unknown", "not-" + str(doc[prop]))]
        branch = dict(b.branches(schema))[str(doc[prop])]
        return out + [x for x in _breakages(b, branch, doc, at) if x[0] != at + (prop,)]
    out: list[tuple[Path_, str, Any]] = []
    if "const" in schema:
        other = f"not-{schema['const']}" if isinstance(schema["const"], str) else schema["const"] + 1
        out.append((at, "not-const", other))
    if "enum" in schema:
        out.append((at, "unknown", "not-" + "-".join(map(str, schema["enum"]))))
    kind = schema.get("type")
    if kind in ("integer", "number"):
        step = 1 if kind == "integer" else 0.5
        if "minimum" in schema:
            out.append((at, "below-minimum", schema["minimum"] - step))
        if "exclusiveMinimum" in schema:
            out.append((at, "at-exclusive-minimum", schema["exclusiveMinimum"]))
        if "maximum" in schema:
            out.append((at, "above-maximum", schema["maximum"] + step))
    if kind == "string" and schema.get("pattern") == "^[0-9a-f]{64}$":
        out.append((at, "not-a-sha256", "not-a-sha256"))
    if kind == "array":
        if schema.get("minItems", 0) >= 1:
            out.append((at, "too-few", doc[: schema["minItems"] - 1]))
        if "maxItems" in schema:
            out.append((at, "too-many", doc + doc[:1]))
        if doc:
            out += _breakages(b, schema["items"], doc[0], at + (0,))
    if kind == "object":
        for k, sub in schema.get("properties", {}).items():
            if k in doc:
                out += _breakages(b, sub, doc[k], at + (k,))
    return out


def _set(doc: Any, at: Path_, value: Any) -> Any:
    doc = copy.deepcopy(doc)
    node = doc
    for k in at[:-1]:
        node = node[k]
    node[at[-1]] = value
    return doc


def invalid(b: _Builder, job: dict[str, Any], valid: dict[str, Any]) -> dict[str, Any]:
    """``invalid_<field>-<what>.json``: a valid fixture with one constraint of the schema broken."""
    out: dict[str, Any] = {}
    for base in ("irradiance-all-optional.json", "sky-envmap.json", "sky-gradient.json", "height-all-optional.json"):
        for at, what, value in _breakages(b, job, valid[base]):
            name = ".".join(str(k) for k in at if not isinstance(k, int)) or "job"
            out.setdefault(f"invalid_{name}-{what}.json", _set(valid[base], at, value))
    return out


def _key(path: str) -> str:
    return path.rsplit(".", 1)[-1].replace("[]", "") or "product"


def expected(doc: dict[str, Any]) -> dict[str, Any]:
    """What the worker's reader makes of ``doc`` (docs/job-format.md's defaults)."""
    s = doc["settings"]
    lighting = doc.get("lighting")
    return {
        "job_id": doc["job_id"], "product": doc["product"], "level": doc["level"],
        "tile": [doc["tile"][k] for k in ("x", "y", "width", "height")],
        "samples": doc["samples"], "seed": doc["seed"],
        "zone": {"resolution": doc["zone"]["resolution"], "levels": doc["zone"]["levels"],
                 "files": sum(1 + len(g.get("resources", [])) for g in doc["zone"]["geometry"])},
        "lighting": None if lighting is None else {
            "sun": "sun" in lighting, "sky": lighting["sky"]["type"],
            "point_lights": len(lighting["point_lights"]), "spot_lights": len(lighting["spot_lights"])},
        "settings": {"max_bounces": s["max_bounces"], "include_direct": s["include_direct"],
                     "ao_radius": s["ao_radius"], "estimator": s.get("estimator", "path"),
                     "target_rel_error": s.get("target_rel_error", 0.0), "area_average": s.get("area_average", True),
                     "skip_emissive": s.get("skip_emissive", False), "sampler": s.get("sampler", "sobol")},
    }


def generate(spec: dict[str, Any]) -> dict[str, str]:
    """File name -> text of every fixture (and expected.json)."""
    b = _Builder(spec)
    job = spec["components"]["schemas"]["LeasePublic"]["properties"]["job"]
    docs: dict[str, Any] = {}
    for product, _ in b.branches(job):
        docs[f"{product}-required.json"] = b.build(job, False, {"": product})
        docs[f"{product}-all-optional.json"] = b.build(job, True, {"": product})
    for product, branch in b.branches(job):  # the first product whose schema has the choice
        for path, name, value in b.choices(branch):
            docs.setdefault(f"{_key(path)}-{name}.json", b.build(job, True, {"": product, path: value}))
    refused = invalid(b, job, docs)
    files = {name: json.dumps(doc, indent=2) + "\n" for name, doc in sorted({**docs, **refused}.items())}
    files["expected.json"] = json.dumps({n: expected(d) for n, d in sorted(docs.items())}, indent=2) + "\n"
    return files


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    out = Path(args[0]) if args else OUT
    out.mkdir(parents=True, exist_ok=True)
    files = generate(yaml.safe_load(SPEC.read_text(encoding="utf-8")))
    for old in out.glob("*.json"):
        if old.name not in files:
            old.unlink()
    for name, text in files.items():
        (out / name).write_text(text, encoding="utf-8")
    print(f"{len(files)} files in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
