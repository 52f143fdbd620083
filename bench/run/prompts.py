"""Operator prompts during a run: asked, answered, journalled, and never while the table moves.

The run asks each prompt of the station (then of the plan) at its moment: the
`before_first_move` ones before anything moves, the `end` ones after the verdict. Who answers
depends on where the run stands:
- the terminal (`northbench run`): the text on stderr, a button's number or name on stdin;
- `--yes`: the first button of every prompt, for an unattended run;
- the operator station (`--station-answers`): the run waits for a line in its run folder's
  `answers.jsonl`, which the station's server appends, so an answer survives a server restart.
Each question and each answer (button, operator, how) is a journal fact, so the report has
them and a resumed run asks only what is still open.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Protocol

from bench.config.prompts import Prompt, PromptWhen
from bench.errors import RunAborted
from bench.run.journal import JournaledState
from bench.run.sequencer import utc_now
from bench.safe_names import printable

ANSWERS_NAME = "answers.jsonl"
# How often a run waiting for the station's answer looks at the answers file (wall seconds).
ANSWER_POLL_S = 0.05

AnswerMode = Literal["terminal", "yes", "station"]


@dataclass(frozen=True)
class Answer:
    button: str
    operator: str | None
    by: str  # "terminal", "--yes" or "station"


class Answerer(Protocol):
    def __call__(self, prompt_id: str, prompt: Prompt) -> Answer: ...


def prompt_id(when: PromptWhen, index: int) -> str:
    """A prompt's name in the journal and the answers file: its moment and its place."""
    return f"{when}-{index}"


def first_button(operator: str | None) -> Answerer:
    def answer(prompt_id: str, prompt: Prompt) -> Answer:
        return Answer(prompt.buttons[0], operator, "--yes")

    return answer


def terminal(operator: str | None, read_line: Callable[[], str] = sys.stdin.readline) -> Answerer:
    def answer(prompt_id: str, prompt: Prompt) -> Answer:
        choices = "  ".join(f"[{n}] {b}" for n, b in enumerate(prompt.buttons, start=1))
        while True:
            print(f"\n{prompt.text}\n{choices}  > ", end="", file=sys.stderr, flush=True)
            line = read_line()
            if not line:
                raise RunAborted(
                    f"prompt {prompt.text!r}: no answer (standard input closed); "
                    "--yes answers every prompt with its first button"
                )
            given = line.strip()
            for number, button in enumerate(prompt.buttons, start=1):
                if given in (str(number), button) or given.casefold() == button.casefold():
                    return Answer(button, operator, "terminal")

    return answer


def from_run_folder(run_dir: Path, operator: str | None) -> Answerer:
    """Wait for `{"prompt": id, "button": ..., "operator": ...}` in the run's answers file;
    a line for another prompt or with a button the prompt does not have is not an answer."""
    path = run_dir / ANSWERS_NAME

    def answer(prompt_id: str, prompt: Prompt) -> Answer:
        while True:
            for line in _lines(path):
                try:
                    given = json.loads(line)
                except json.JSONDecodeError:
                    continue
                if (
                    isinstance(given, dict)
                    and given.get("prompt") == prompt_id
                    and given.get("button") in prompt.buttons
                ):
                    name = given.get("operator")
                    return Answer(
                        given["button"], name if isinstance(name, str) else operator, "station"
                    )
            time.sleep(ANSWER_POLL_S)  # a signal (Abort) interrupts the wait

    return answer


def _lines(path: Path) -> list[str]:
    try:
        text = path.read_text(encoding="utf-8")
    except (FileNotFoundError, UnicodeDecodeError):
        return []
    # A line still being written has no newline yet: it is read on the next look.
    return text.splitlines()[: text.count("\n")]


def answerer_for(mode: AnswerMode, run_dir: Path, operator: str | None) -> Answerer:
    if mode == "yes":
        return first_button(operator)
    if mode == "station":
        return from_run_folder(run_dir, operator)
    return terminal(operator)


class OperatorPrompts:
    """The prompts of one run, each asked once (a resumed run skips those answered)."""

    def __init__(self, prompts: Sequence[Prompt], facts: JournaledState, answerer: Answerer):
        self._prompts = list(prompts)
        self._facts = facts
        self._answerer = answerer

    def ask(self, when: PromptWhen) -> None:
        answered = {p["id"] for p in self._facts.state.prompts if p["button"] is not None}
        for index, prompt in enumerate(self._prompts):
            name = prompt_id(prompt.when, index)
            if prompt.when != when or name in answered:
                continue
            self._facts.record(
                "prompt", prompt={"id": name, **prompt.model_dump()}, asked=utc_now()
            )
            answer = self._answerer(name, prompt)
            self._facts.record(
                "answer",
                prompt=name,
                button=answer.button,
                operator=None if answer.operator is None else printable(answer.operator),
                by=answer.by,
                answered=utc_now(),
            )
