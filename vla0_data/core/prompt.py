"""The official VLA-0 system prompt and chat layout.

The text is the official code's, verbatim (it differs from the paper's "space-separated").
Messages use the Hugging Face conversational form (``{"role", "content": [parts]}``) that chat
templates, TRL and processors all accept.
"""

from __future__ import annotations

from typing import Any

from vla0_data.errors import Vla0Error

Message = dict[str, Any]
# The longest instruction taken (the pipeline schema's bound on ``task``, too): it is repeated in
# every row's prompt, so a megabyte of text costs a megabyte a row; real instructions are a line.
MAX_TASK_CHARS = 4096


def check_instruction(text: str, where: str) -> None:
    if len(text) > MAX_TASK_CHARS:
        raise Vla0Error(
            f"{where}: the task is {len(text)} characters, more than {MAX_TASK_CHARS} "
            "(it is repeated in every row's prompt)"
        )


def system_prompt(horizon: int, dims: int, bins: int = 1000) -> str:
    return (
        f"Analyze the input image and predict robot actions for the next {horizon} timesteps. "
        f"Each action has {dims} dimensions. Output a single sequence of {horizon * dims} integers "
        f"(0-{bins} each), representing the {horizon} timesteps sequentially. "
        "Provide only space separated numbers. Nothing else."
    )


def prompt_messages(system: str, instruction: str, n_images: int = 1) -> list[Message]:
    """System turn, then a user turn with ``n_images`` image placeholders before the instruction."""
    user: list[dict[str, Any]] = [{"type": "image"} for _ in range(n_images)]
    user.append({"type": "text", "text": instruction})
    return [
        {"role": "system", "content": [{"type": "text", "text": system}]},
        {"role": "user", "content": user},
    ]


def completion_messages(action_text: str) -> list[Message]:
    return [{"role": "assistant", "content": [{"type": "text", "text": action_text}]}]


def chat_turns(
    system: str, instruction: str, action_text: str | None = None, n_images: int = 1
) -> list[Message]:
    """The full conversation; without ``action_text`` it ends at the user turn (for generation)."""
    turns = prompt_messages(system, instruction, n_images)
    if action_text is not None:
        turns += completion_messages(action_text)
    return turns
