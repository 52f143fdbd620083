"""Load a TOML file into a pydantic model, turning every failure into one BadInput line.

Operators mistype files; what they need is the file, the key and the value that is wrong,
not a traceback. pydantic already locates each error; this module only words it.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Annotated, Any, TypeVar

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from bench.errors import BadInput
from bench.safe_names import printable

ModelT = TypeVar("ModelT", bound=BaseModel)
# An azimuth-like angle in a file: a heading, a slot's offset on the table.
Heading = Annotated[float, Field(ge=0, lt=360)]


class StrictModel(BaseModel):
    """A config section: unknown keys are errors, values are not coerced across types."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


def describe_validation_error(source: str, error: ValidationError) -> str:
    """The first error of a validation as `source: key.path: message (value: ...)`."""
    first = error.errors()[0]
    # A key is data from the file: escaped, so a newline in it cannot make a second line.
    location = ".".join(printable(str(part)) for part in first["loc"]) or "(top level)"
    message = first["msg"]
    if first["type"] == "extra_forbidden":
        message = "unknown key"
    value = first.get("input")
    return f"{source}: {location}: {message} (value: {value!r})"


def read_toml(path: Path) -> dict[str, Any]:
    try:
        text = path.read_bytes().decode("utf-8")
    except OSError as exc:
        raise BadInput(f"{path}: cannot read file: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise BadInput(f"{path}: not UTF-8 text at byte {exc.start}") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise BadInput(f"{path}: malformed TOML: {exc}") from None
    except RecursionError:
        raise BadInput(f"{path}: malformed TOML: nested too deeply") from None


def validate(source: str, data: Any, model: type[ModelT]) -> ModelT:
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise BadInput(describe_validation_error(source, exc)) from None


def load_toml(path: Path, model: type[ModelT]) -> ModelT:
    """Read and validate `path`; any problem raises BadInput naming file, key and value."""
    return validate(str(path), read_toml(path), model)
