"""Checkpoint → model bundle: ``detector.onnx`` (normalised window → error vector),
``classifier.onnx`` (normalised window → class log-probabilities), ``namer.onnx`` when the
checkpoint has the partial-loss namer (normalised window → motor log-probabilities) and
``manifest.json``. Export checks torch against ONNX Runtime on 100 windows and refuses a bundle
that differs by > 1e-4."""

from __future__ import annotations

import dataclasses
import json
import logging
import warnings
from pathlib import Path

import numpy as np
import torch

from fdid import __version__
from fdid.bundle import CLASSIFIER, DETECTOR, FORMAT, MANIFEST, NAMER, sha256_file
from fdid.errors import BundleError, DataError
from fdid.hover import HoverConfig
from fdid.learn.config import TrainConfig, from_dict
from fdid.learn.models import AutoEnc, Dclnn, ErrorHead, ProbHead

log = logging.getLogger(__name__)
PARITY_TOL = 1e-4
OPSET = 17


def load_checkpoint(ckpt: Path) -> tuple[TrainConfig, dict, AutoEnc, Dclnn, np.ndarray]:
    """Config, state, the two networks and the parity windows of a ``fdid train`` output."""
    try:
        cfg = from_dict(TrainConfig, json.loads((ckpt / "config.json").read_text()))
        state = json.loads((ckpt / "state.json").read_text())
        ae = AutoEnc(cfg.autoenc)
        ae.load_state_dict(torch.load(ckpt / "autoenc.pt", weights_only=True))
        net = Dclnn(cfg.dclnn)
        net.load_state_dict(torch.load(ckpt / "dclnn.pt", weights_only=True))
        parity = np.load(ckpt / "parity_windows.npy")
    except (OSError, json.JSONDecodeError, KeyError, RuntimeError) as e:
        raise DataError(f"{ckpt}: not a complete fdid checkpoint ({e})") from None
    return cfg, state, ae.eval(), net.eval(), parity


def load_namer(ckpt: Path, cfg: TrainConfig) -> Dclnn | None:
    """The checkpoint's partial-loss namer, or None when it has none."""
    path = ckpt / "namer.pt"
    if not path.is_file():
        return None
    namer = Dclnn(dataclasses.replace(cfg.dclnn, n_classes=4))
    try:
        namer.load_state_dict(torch.load(path, weights_only=True))
    except (OSError, RuntimeError) as e:
        raise DataError(f"{path}: not this checkpoint's namer ({e})") from None
    return namer.eval()


def to_onnx(module: torch.nn.Module, window: int, channels: int, out: Path, name: str) -> None:
    """``module`` as an ONNX graph, input ``x`` (batch, window, channels) → output ``name``."""
    x = torch.zeros(1, window, channels)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the legacy exporter warns about batch_first LSTMs
        torch.onnx.export(
            module, (x,), str(out), input_names=["x"], output_names=[name],
            dynamic_axes={"x": {0: "batch"}, name: {0: "batch"}}, opset_version=OPSET,
            dynamo=False,
        )  # fmt: skip


def _parity(module: torch.nn.Module, path: Path, x: np.ndarray) -> float:
    from fdid.bundle import _session

    with torch.no_grad():
        want = module(torch.from_numpy(x)).numpy()
    got = _session(path, 1).run(None, {"x": x})[0]
    return float(np.max(np.abs(want - got)))


# what the daemon pairs with each IMU sample (fdid.motor_outputs), as the training data had it
OUTPUTS_INPUT = {
    "messages": ["SERVO_OUTPUT_RAW", "ACTUATOR_OUTPUT_STATUS"],
    "motors": [1, 2, 3, 4],
    "scale": "(pulse - pwm_min_us) / (pwm_max_us - pwm_min_us), clipped to 0..1",
    "pairing": "the latest outputs at or before each IMU sample, in vehicle time",
    "stale_s": 0.1,
}


def export(ckpt: Path, out: Path, command: str = "") -> dict:
    """Write the bundle; return its manifest."""
    cfg, state, ae, net, parity = load_checkpoint(ckpt)
    out.mkdir(parents=True, exist_ok=True)
    dc = cfg.data
    c = cfg.autoenc.channels
    to_onnx(ErrorHead(ae).eval(), dc.window, c, out / DETECTOR, "errors")
    to_onnx(ProbHead(net).eval(), dc.window, c, out / CLASSIFIER, "log_probabilities")
    diffs = {
        "detector": _parity(ErrorHead(ae).eval(), out / DETECTOR, parity),
        "classifier": _parity(ProbHead(net).eval(), out / CLASSIFIER, parity),
    }
    namer = load_namer(ckpt, cfg)
    (out / NAMER).unlink(missing_ok=True)  # not a file of this bundle unless exported below
    if namer is not None:
        to_onnx(ProbHead(namer).eval(), dc.window, c, out / NAMER, "log_probabilities")
        diffs["namer"] = _parity(ProbHead(namer).eval(), out / NAMER, parity)
    for name, diff in diffs.items():
        log.info(
            "parity %s: max |torch - onnxruntime| = %.2e over %d windows", name, diff, len(parity)
        )
        if not diff <= PARITY_TOL:
            raise BundleError(
                f"{name}: ONNX Runtime differs from torch by {diff:.2e} "
                f"(> {PARITY_TOL:g}); bundle not written"
            )
    meta = state.get("meta", {})
    outputs = "outputs" in dc.channels or "hover" in dc.channels
    hover = {"hover": HoverConfig().as_dict()} if "hover" in dc.channels else {}
    manifest = {
        "format": FORMAT,
        "fdid_version": __version__,
        "input": {
            "channels": list(dc.channels),
            "rate_hz": dc.rate_hz,
            "window": dc.window,
            "stride": dc.stride,
            "source": dc.source,
            "units": "SI: accel m/s², gyro rad/s, mag gauss; body axes FRD"
            + ("; outputs: each motor's command 0..1 of its PWM range" if outputs else "")
            + ("; hover: the command less the hover command learnt in flight" if hover else ""),
            "inputs": ["imu", "outputs"] if outputs else ["imu"],
            **({"outputs": {**OUTPUTS_INPUT, **hover}} if outputs else {}),
        },
        "normalisation": state["normalisation"],
        "detector": {
            "file": DETECTOR,
            "model": "AutoEnc",
            "config": cfg.autoenc.as_dict(),
            "error_vector": "log MSE per channel over the window, then over its last "
            f"{cfg.autoenc.tail} samples",
            "mahalanobis_mean": state["mahalanobis_mean"],
            "mahalanobis_inv_cov": state["mahalanobis_inv_cov"],
            "threshold": state["threshold"],
            "threshold_choice": state.get("threshold_choice", {}),
        },
        "decision": dict(cfg.decision.__dict__),
        "classifier": {
            "file": CLASSIFIER,
            "model": "DCLNN",
            "config": cfg.dclnn.as_dict(),
            "classes": state["classes"],
            "fault_threshold": state.get("fault_threshold"),
            "fault_threshold_choice": state.get("fault_threshold_choice"),
            "slow_threshold": state.get("slow_threshold"),
            "slow_threshold_choice": state.get("slow_threshold_choice"),
            **(
                {
                    "thrust_threshold": state.get("thrust_threshold"),
                    "thrust_threshold_choice": state.get("thrust_threshold_choice"),
                }
                if cfg.decision.thrust_trigger
                else {}
            ),
            **(
                {
                    "trim_threshold": state.get("trim_threshold"),
                    "trim_threshold_choice": state.get("trim_threshold_choice"),
                }
                if cfg.decision.trim_trigger
                else {}
            ),
        },
        **({"namer": _namer_entry(namer, state)} if namer is not None else {}),
        "training": {
            "seed": cfg.seed,
            "data": meta.get("data", []),
            "command": meta.get("command", ""),
            "export_command": command,
            "flights": {k: len(v) for k, v in state.get("flights", {}).items()},
            "torch": torch.__version__,
        },
        "parity_max_abs_diff": diffs,
        "files": {
            name: sha256_file(out / name)
            for name in (DETECTOR, CLASSIFIER, *((NAMER,) if namer is not None else ()))
        },
    }
    (out / MANIFEST).write_text(json.dumps(manifest, indent=1) + "\n")
    return manifest


def _namer_entry(namer: Dclnn, state: dict) -> dict:
    info = state.get("namer", {})
    return {
        "file": NAMER,
        "model": "DCLNN",
        "config": namer.cfg.as_dict(),
        "motors": info.get("motors", [1, 2, 3, 4]),
        "windows": info.get("windows"),
        "use": "names a partial loss's motor from the mean of its probabilities over the first "
        "decision.partial_span_s of the evidence run that led to the trigger",
    }
