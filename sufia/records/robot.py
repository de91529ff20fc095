"""Robot and simulator state records: each arm's measured state, the ground-truth poses of the
scene, and the simulator's integration-state checkpoints.

ArmState and ObjectPoses are frozen dataclasses of numpy arrays (built every 20 ms of sim time on
the stepping path, written as ROS 2 CDR, never validated); each field's description is in its
``metadata``. SimCheckpoint is a JSON record: its JSON Schema is generated from the model, once.
"""

from __future__ import annotations

import base64
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

import numpy as np
from pydantic import Field, model_validator

from .base import JsonRecord
from .names import Kind


def _doc(description: str) -> dict[str, str]:
    """A dataclass field's description, as the metadata ``dataclasses.fields`` shows."""
    return {"description": description}


@dataclass(frozen=True)
class ArmState:
    """One arm's measured state: CRTK measured_js, measured_cp and jaw/measured_js."""

    kind: ClassVar[str] = Kind.ARM_STATE
    arm: str = field(metadata=_doc("Arm name, e.g. 'PSM1' (the topic prefix)."))
    sim_time_s: float = field(metadata=_doc("Simulated time, seconds (files hold it to the nanosecond)."))
    joint_names: tuple[str, ...] = field(metadata=_doc("Names of the arm's joints, in the order of positions and velocities."))
    positions: np.ndarray = field(metadata=_doc("Joint positions: radians, metres for the insertion joint."))
    velocities: np.ndarray = field(metadata=_doc("Joint velocities: rad/s, m/s for the insertion joint."))
    tip_position: np.ndarray = field(metadata=_doc("(3,) tool tip position in the world, metres."))
    tip_quaternion: np.ndarray = field(metadata=_doc("(4,) tool tip orientation, w x y z."))
    jaw_angle: float = field(metadata=_doc("Jaw opening angle, radians."))
    jaw_velocity: float = field(default=0.0, metadata=_doc("Jaw opening rate, rad/s."))


@dataclass(frozen=True)
class ObjectPoses:
    """Ground-truth poses of the scene objects and tool tips (published on /tf)."""

    kind: ClassVar[str] = Kind.OBJECT_POSES
    sim_time_s: float = field(metadata=_doc("Simulated time, seconds (files hold it to the nanosecond)."))
    poses: dict[str, tuple[np.ndarray, np.ndarray]] = field(metadata=_doc(
        "Frame name -> (position (3,) metres, quaternion (4,) w x y z) in the world."))


class SimCheckpoint(JsonRecord):
    """MuJoCo integration state (mjSTATE_INTEGRATION) for bit-for-bit comparisons.

    Construct it with ``state=`` a float64 array; it is held (and written) as its little-endian
    bytes in base64, so it round-trips bit for bit. ``.state`` gives the array back."""

    kind: Literal["sim_checkpoint"] = Field("sim_checkpoint", description="Record kind tag.")
    step: int = Field(description="Number of physics steps taken when the state was read.")
    sha256: str = Field(description="sha256 of the state's float64 bytes.")
    shape: list[int] = Field(description="Shape of the state array.")
    state_f64le_b64: str = Field(
        description="The float64 state as little-endian bytes, base64 (bit-exact).",
        json_schema_extra={"contentEncoding": "base64"})

    @model_validator(mode="before")
    @classmethod
    def _encode_state(cls, data: Any) -> Any:
        if isinstance(data, dict) and "state" in data:
            data = dict(data)
            state = np.ascontiguousarray(data.pop("state"), dtype="<f8")
            data["shape"] = list(state.shape)
            data["state_f64le_b64"] = base64.b64encode(state.tobytes()).decode()
        return data

    @property
    def state(self) -> np.ndarray:
        """The state as a (writable, native float64) array."""
        raw = np.frombuffer(base64.b64decode(self.state_f64le_b64), dtype="<f8")
        return raw.reshape(self.shape).astype(np.float64)
