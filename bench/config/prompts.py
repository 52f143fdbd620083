"""Operator prompts: the physical handling a run waits for, declared where it belongs.

A station file (and, optionally, a plan) lists them:

    [[prompts]]
    when = "before_first_move"        # or "end": after the verdict, before the report
    text = "Mount the units and close the cover"
    buttons = ["Done"]                # the first button is what --yes answers

The run asks each prompt once; the table never moves while one is open.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from bench.config.loader import StrictModel

PromptWhen = Literal["before_first_move", "end"]
ButtonText = Annotated[str, Field(min_length=1, max_length=40)]


class Prompt(StrictModel):
    when: PromptWhen
    text: str = Field(min_length=1, max_length=500)
    buttons: list[ButtonText] = Field(default_factory=lambda: ["Done"], min_length=1, max_length=4)
