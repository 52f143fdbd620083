"""Test helpers: write Python data as TOML text, and hypothesis strategies for TOML values.

The standard library reads TOML but cannot write it, and the fuzz tests need to turn random
or mutated documents back into files. Every table is written inline, which TOML allows for
any document whose keys are all quoted.
"""

from __future__ import annotations

import json
import math
from typing import Any

from hypothesis import strategies as st


def toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        # A JSON string is a TOML basic string once DEL, which TOML wants escaped, is.
        return json.dumps(value, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(item) for item in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{toml_value(k)} = {toml_value(v)}" for k, v in value.items()) + "}"
    raise TypeError(f"TOML has no {type(value).__name__}")


def toml_document(data: dict[str, Any]) -> str:
    return "".join(f"{toml_value(key)} = {toml_value(value)}\n" for key, value in data.items())


# Text without surrogates (TOML files are UTF-8) and without line breaks or control characters
# in keys (see the loader's known issue in test_config_fuzz.py).
TEXT = st.text(st.characters(exclude_categories=["Cs"]), max_size=12)
KEY_TEXT = st.text(st.characters(exclude_categories=["Cs", "Cc", "Zl", "Zp"]), max_size=12)

SCALARS = st.one_of(
    st.booleans(),
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
    st.integers(min_value=-1000, max_value=1000),
    st.floats(),
    st.floats(min_value=-400, max_value=400),
    TEXT,
)


def values(keys: st.SearchStrategy[str]) -> st.SearchStrategy[Any]:
    """Scalars, lists and tables of them, a few levels deep, with keys drawn from `keys`."""
    return st.recursive(
        SCALARS,
        lambda inner: st.one_of(
            st.lists(inner, max_size=4),
            st.dictionaries(keys, inner, max_size=4),
        ),
        max_leaves=12,
    )
