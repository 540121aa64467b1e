"""A models folder: an IMU-only bundle, and beside it (in ``outputs/``) a bundle that also reads
the vehicle's motor outputs (issue "Motor outputs"). The daemon runs the outputs bundle while the
outputs come in and the IMU-only one whenever they do not (:mod:`fdid.twopath`); a folder with
only an outputs bundle is refused, since nothing could decide when the outputs stop.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fdid.bundle import MANIFEST, Bundle, load_bundle
from fdid.errors import BundleError

OUTPUTS_DIR = "outputs"  # the motor-outputs bundle's folder inside a models folder
OUTPUT_MESSAGES = "SERVO_OUTPUT_RAW or ACTUATOR_OUTPUT_STATUS"


@dataclass
class Models:
    """The bundles of a models folder: ``imu`` always, ``outputs`` where there is one."""

    imu: Bundle
    outputs: Bundle | None = None

    def without_gate(self) -> None:
        """Every window through the models (the daemon's ``model_gate: false``)."""
        for b in (self.imu, self.outputs):
            if b is not None:
                b.gate_limits = None

    def pipeline(self, config: Any = None) -> Any:
        """The daemon's pipeline: one path, or both side by side (``config``: a
        :class:`fdid.pipeline.PipelineConfig` for both, default its defaults)."""
        from fdid.pipeline import Pipeline
        from fdid.twopath import TwoPathPipeline

        if self.outputs is None:
            return Pipeline(self.imu, config)
        return TwoPathPipeline(Pipeline(self.imu, config), Pipeline(self.outputs, config))


def needs_outputs(bundle: Bundle) -> bool:
    from fdid.windows import needs_outputs as reads

    return reads(bundle.channels)


def outputs_bundle_dir(path: str | Path) -> Path | None:
    """``path/outputs`` when it holds a bundle."""
    d = Path(path) / OUTPUTS_DIR
    return d if (d / MANIFEST).is_file() else None


def load_models(
    path: str | Path, threads: int = 1, batch: int | None = None, use_outputs: bool = True
) -> Models:
    """The bundles of ``path``; ``use_outputs`` False leaves an outputs bundle beside it unused.
    A BundleError for a folder whose main bundle needs the motor outputs, or whose outputs bundle
    does not need them or has another rate."""
    imu = load_bundle(path, threads, batch)
    if needs_outputs(imu):
        raise BundleError(
            f"{path}: this bundle reads the motor outputs ({OUTPUT_MESSAGES}) beside the IMU; "
            f"the daemon needs an IMU-only bundle for when they stop: put it in "
            f"DIR/{OUTPUTS_DIR}/ beside an IMU-only bundle in DIR"
        )
    sub = outputs_bundle_dir(path)
    if sub is None or not use_outputs:
        return Models(imu)
    out = load_bundle(sub, threads, batch)
    if not needs_outputs(out):
        raise BundleError(f"{sub}: a bundle in {OUTPUTS_DIR}/ must read the motor outputs")
    if out.rate_hz != imu.rate_hz:
        raise BundleError(
            f"{sub}: model rate {out.rate_hz:g} Hz, the IMU-only bundle's {imu.rate_hz:g} Hz: "
            "the two paths must share one IMU rate"
        )
    return Models(imu, out)


def refuse_without_outputs(bundle: Bundle, where: str) -> None:
    """A BundleError when ``bundle`` reads the motor outputs and ``where`` (a recording, a
    campaign) has none."""
    if needs_outputs(bundle):
        raise BundleError(
            f"{bundle.path}: this bundle reads the motor outputs ({OUTPUT_MESSAGES}) and "
            f"{where} has none; use an IMU-only bundle (the models folder above it)"
        )
