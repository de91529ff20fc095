"""Scene context (``--scene-context MODEL``): a vision model describes the endoscope image before planning.

The paper notes that for vessel dilation GPT-4V looked at the scene first. Here, before the
planner's first call, the loop renders the endoscope frame exactly as a perception query does
(recorded as a camera frame with reason ``scene_context``), sends its RGB image as a PNG data URL
with :data:`SCENE_INSTRUCTION` and the task's instruction to the vision model, and adds the
answer to the planner's first user message under :data:`SCENE_SECTION_HEADING`.

The call is recorded like the planner's (LLMRequest/LLMResponse with ``purpose="scene_context"``)
but numbered -1, -2, ... so that the planner's calls keep their numbers 0, 1, ...; its request
names the frame (``images[].frame_index``) and the sha256 of the PNG it sent, not the bytes.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from typing import Any

import numpy as np

from sufia.llm.base import LLMBackend
from sufia.records import ChatMessage

SCENE_SYSTEM_PROMPT = (
    "You describe endoscope images of a surgical training scene for a robot assistant that plans "
    "with code. Be factual and brief; say only what you can see."
)
SCENE_INSTRUCTION = (
    "This is the endoscope image of the scene before the robot plans the task below. In at most five "
    "sentences, describe what in the image matters for the task: the objects you see, where they lie "
    "relative to each other and to the image edges, and anything that may hinder the task (an object "
    "occluded, missing or out of place). Do not plan and do not write code.\n\nTask: {instruction}"
)
SCENE_SECTION_HEADING = "## Scene description (from a vision model that saw the endoscope image before planning)"
SCENE_SECTION_END = "## End of scene description"
# A description is a few sentences: a short answer bounds the call and the prompt it grows.
SCENE_MAX_TOKENS = 400


@dataclass(frozen=True)
class SceneContext:
    """The vision model and the parameters its one call is sent with."""

    backend: LLMBackend
    parameters: dict[str, Any]


def scene_parameters(model_parameters: dict[str, Any]) -> dict[str, Any]:
    """The parameters of the scene-context call: the model's own, with a short answer."""
    return {**model_parameters, "max_tokens": SCENE_MAX_TOKENS}


def scene_messages(instruction: str) -> list[ChatMessage]:
    """The scene-context request's text (the image goes with the user message)."""
    return [ChatMessage(role="system", content=SCENE_SYSTEM_PROMPT),
            ChatMessage(role="user", content=SCENE_INSTRUCTION.format(instruction=instruction))]


def with_scene_description(instruction: str, description: str) -> str:
    """The planner's first user message: the instruction, then the description in its own section."""
    return f"{instruction}\n\n{SCENE_SECTION_HEADING}\n{description.strip()}\n{SCENE_SECTION_END}"


def png_bytes(rgb: np.ndarray) -> bytes:
    """The frame's RGB image as PNG (lossless: the image decodes to the recorded pixels)."""
    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(rgb, dtype=np.uint8)).save(buffer, format="PNG")
    return buffer.getvalue()
