"""Type stubs of the Rust extension module ``tightpack._core``.

Every ``seed`` / ``seeds`` argument is an int in ``[0, 2**63)``; where seeds
``seed + k`` follow (``episodes``, ``num_envs``) the last one too. Others
raise ``tightpack.errors.ConfigError`` naming the range (never reduced).
"""

from typing import Any, Protocol, Sequence

import numpy as np
import numpy.typing as npt

__version__: str

class Batch:
    """``num_envs`` environments of one id, stepped in parallel into bound numpy arrays.

    A panic in the core under any method raises ``tightpack.errors.InternalError``
    (never ``PanicException``); in ``reset``/``step`` the env that panicked is
    named, needs a reset (``needs_reset``) and the others complete the call.
    """

    def __init__(
        self, env_id: str, num_envs: int, num_threads: int = 0, options_json: str = "{}", record_dir: str | None = None
    ) -> None: ...
    @property
    def num_envs(self) -> int: ...
    @property
    def spec(self) -> dict[str, Any]: ...
    @property
    def needs_reset(self) -> list[bool]:
        """Which envs must be reset before they step again (episode over, never started, or abandoned after a panic)."""
        ...
    def bind(
        self,
        obs: list[npt.NDArray[Any]],
        final_obs: list[npt.NDArray[Any]],
        reward: npt.NDArray[np.float32],
        terminated: npt.NDArray[np.bool_],
        truncated: npt.NDArray[np.bool_],
        info: npt.NDArray[np.float64],
        final_info: npt.NDArray[np.float64],
    ) -> None: ...
    def reset(self, seeds: Sequence[int | None]) -> None: ...
    def step(self, actions: npt.NDArray[np.float32], autoreset: bool) -> None: ...
    def render(self, index: int) -> npt.NDArray[np.uint8]: ...
    def baseline_actions(self) -> npt.NDArray[np.float32]: ...
    def stop_recording(self) -> list[str]: ...

def env_ids() -> list[str]: ...
def env_spec(env_id: str, options_json: str = "{}") -> dict[str, Any]: ...
def _raise_core_error(kind: str, message: str) -> None:
    """Raise the exception of core error ``kind`` (``config``, ``parse``, ``scenario``, ``command``,
    ``not_found``, ``io``, ``internal``); ``panic`` panics under the boundary guard (``InternalError``)."""
    ...
def bench_raw(env_id: str, num_envs: int, steps: int, num_threads: int = 0, options_json: str = "{}", seed: int = 0) -> float: ...


def bench_soapbin(quick: bool = False) -> str:
    """The soap-bin benchmark figures (S, A, B, C, D; sleeping off and on) as JSON."""
    ...


def builtin_cell_toml(name: str) -> str:
    """The text of a shipped cell TOML: ``"default"`` or ``"fast"`` (cameras at 320x240)."""
    ...


def build_profile() -> str:
    """``"release"`` or ``"debug"``: the cargo profile this extension was built with."""
    ...


def evaluate_scripted(
    pipeline: str,
    noise: str,
    episodes: int,
    seed: int = 0,
    threads: int = 0,
    cell_toml: str | None = None,
    scenario_toml: str | None = None,
    record_dir: str | None = None,
    provide_mask: bool = True,
    ablation_json: str | None = None,
) -> tuple[str, str]:
    """Run the scripted pipeline; returns (report JSON, table).
    ``ablation_json``: a JSON object with any of ``expansion_x_noise``,
    ``raise_x_height``, ``constant_push_m`` (Sec. VI-E's ablations)."""

def recording_summary(path: str) -> str:
    """A printable summary of an MCAP recording."""

class DepthCamera(Protocol):
    """What ``deploy_policy`` accepts as ``camera`` (e.g.
    ``tightpack.hardware.SR300Cameras``): ``capture(camera, stamp_s)`` returns
    ``{"depth_m": float32 H x W, "intrinsics": {width, height, fx, fy, cx, cy},
    "world_from_camera": 4 x 4}`` for camera ``"init"`` or ``"goal"`` (``"goal1"``,
    ``"goal2"``, ... for a cell's extra goal bins)."""

    def capture(self, camera: str, stamp_s: float) -> dict[str, Any]: ...

def deploy_policy(
    policy: str,
    cell_toml: str | None = None,
    hardware_toml: str | None = None,
    scenario_toml: str | None = None,
    seed: int = 0,
    noise: str = "none",
    dry_run: bool = False,
    record_dir: str | None = None,
    emulate: bool = False,
    camera: DepthCamera | None = None,
    faults_json: str | None = None,
    emulator_json: str | None = None,
) -> str:
    """Run ``scripted-v1`` .. ``scripted-v5`` on the real cell (FRI client,
    ``camera``) or the emulated one (``emulate``); returns the report JSON
    (the keys of ``evaluate_scripted`` plus ``deploy``). ``emulator_json``
    (emulation only) overrides fields of the hardware config's
    ``[emulator]`` section, e.g. ``{"realtime": true, "packet_loss": 0.05}``
    (the realtime rehearsal; its figures are ``deploy.realtime``). ``PATH.zip`` SB3
    policies are refused here: they run through :class:`CellPolicyEnv`
    (``tightpack deploy --env``)."""

class CellPolicyEnv:
    """A primitive-level env id (``tightpack/PackPlace-v0``,
    ``PackResidual-v0``, ``PackPrimitive-v1``) on the cell for a learned
    policy (one episode): the emulated cell (``emulate``) or the real one
    (``camera``). Observations come from the cell's cameras with the arm
    moved home (never simulator ground truth); rewards and the info
    statistics from the simulator behind the emulated cell (on the real cell
    only the terms without ground truth). ``env_kwargs_json``: the training's
    env options; the cell, scenario and noise are the deploy's (as for
    ``deploy_policy``). A panic under a call raises ``InternalError`` and
    aborts the episode: ``observe``/``step``/``baseline_action`` refuse
    after it, ``finish`` still ends it."""

    def __init__(
        self,
        env_id: str,
        env_kwargs_json: str = "{}",
        cell_toml: str | None = None,
        hardware_toml: str | None = None,
        scenario_toml: str | None = None,
        seed: int = 0,
        noise: str = "none",
        dry_run: bool = False,
        record_dir: str | None = None,
        emulate: bool = False,
        camera: DepthCamera | None = None,
        faults_json: str | None = None,
        policy_name: str = "policy.zip",
        emulator_json: str | None = None,
    ) -> None: ...
    def spec(self) -> dict[str, Any]:
        """The spec dict (as ``env_spec``)."""
    def observe(self) -> dict[str, np.ndarray]:
        """The current observation (fresh arrays in the spec's shapes)."""
    def step(self, action: list[float]) -> tuple[float, bool, bool, dict[str, float]]:
        """One step: ``(reward, terminated, truncated, info)``."""
    def baseline_action(self) -> list[float]:
        """The id's scripted baseline (V2's own placement plan, the zero
        residual, V1's primitive choice from the last captures)."""
    def ended(self) -> bool:
        """Whether the episode ended (or a panic aborted it)."""
    def finish(self) -> str:
        """End the episode; the report JSON (``deploy``, ``final_metrics``,
        ``pipeline``, ``steps``)."""

def _capture_through_bridge(camera: DepthCamera, name: str) -> list[float]:
    """One capture of ``camera`` through the cell's bridge and checks: the
    world-frame points (flat, x y z per valid pixel). For tests."""

def verify_recording(path: str) -> tuple[bool, str]:
    """Re-simulate a recording from its config, seed and command log; returns (ok, report)."""
