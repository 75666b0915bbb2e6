"""Writing study dicts as TOML for the tests (booleans, NaN and infinities included, to test bad files)."""

import json
import math


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float) and not math.isfinite(v):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):  # an inline table
        return "{ " + ", ".join(f"{json.dumps(a)} = {toml_value(b)}" for a, b in v.items()) + " }"
    return json.dumps(v)


def to_toml(d: dict) -> str:
    """Top-level keys, then tables (dict values), then arrays of tables (lists of dicts)."""
    lines, tables = [], []
    for k, v in d.items():
        if isinstance(v, dict):
            tables.append(f"[{k}]\n" + "\n".join(f"{a} = {toml_value(b)}" for a, b in v.items()))
        elif isinstance(v, list) and v and isinstance(v[0], dict):
            for item in v:
                tables.append(f"[[{k}]]\n" + "\n".join(f"{a} = {toml_value(b)}" for a, b in item.items()))
        else:
            lines.append(f"{k} = {toml_value(v)}")
    return "\n".join(lines) + "\n\n" + "\n\n".join(tables) + "\n"
