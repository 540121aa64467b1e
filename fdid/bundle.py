"""The model bundle: two ONNX files (three with the partial-loss namer) and ``manifest.json``
(channels, rate, window, stride, normalisation, Mahalanobis mean and inverse covariance, threshold
and debounce, classes, training data seed and command, sha256 of each file). Loading verifies
all of it, so a corrupt or mismatched bundle is a clear error, never a wrong answer."""

from __future__ import annotations

import hashlib
import json
import shutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from fdid.classes import FaultClass, parse_class
from fdid.decision import Decider, DecisionConfig
from fdid.errors import BundleError
from fdid.gate import GATE_FEATURES, N_FEATURES, calm, gate_features
from fdid.hover import HoverConfig
from fdid.scoring import Mahalanobis
from fdid.thrust import WindowDrop
from fdid.torque import (
    TorqueModel,
    at_windows,
    class_directions,
    read_series,
    residual_series,
)
from fdid.trim import STATISTICS as TRIM_STATISTICS
from fdid.trim import new_rows, trim_series
from fdid.windows import Normaliser, channel_indices, command_columns, reads_hover

if TYPE_CHECKING:
    from fdid.dataset import FlightData

MANIFEST = "manifest.json"
FORMAT = "fdid-bundle/2"  # 2: the classifier gives log-probabilities
DETECTOR, CLASSIFIER, NAMER = "detector.onnx", "classifier.onnx", "namer.onnx"
FIRST_MEMBER = "classifier-first.onnx"  # an averaged classifier's first member alone
REST_MEMBERS = "classifier-rest.onnx"  # ... and the rest of the average, fed the first's output


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


@dataclass
class Bundle:
    """A loaded, verified bundle with its ONNX Runtime sessions."""

    path: Path
    manifest: dict[str, Any]
    rate_hz: float
    window: int
    stride: int
    channels: list[int]
    normaliser: Normaliser
    scorer: Mahalanobis
    threshold: float
    decision: DecisionConfig
    classes: tuple[FaultClass, ...]
    detector: Any  # onnxruntime.InferenceSession
    classifier: Any
    fault_threshold: float | None = None  # classifier trigger (fault evidence), if any
    slow_threshold: float | None = None  # its slow trigger (lower, debounced longer), if any
    namer: Any = None  # the partial-loss namer's session, if the bundle has one
    namer_motors: tuple[int, ...] = ()  # the motor of each of its outputs
    gate_limits: np.ndarray | None = None  # the gate's limits (fdid.gate), if any
    thrust_threshold: float | None = None  # the thrust trigger's (fdid.thrust), if any
    thrust_drop: WindowDrop | None = None  # ... and the drop of its windows
    trim_threshold: float | None = None  # the trim trigger's (fdid.trim), if any
    # an averaged classifier's (fdid average) first member alone, and the log P(no fault) above
    # which it decides alone (see decision_log_probabilities); None: the average always runs
    first_member: Any = None
    first_alone_log_none: float | None = None
    # the rest of the average (inputs x and the first member's log-probabilities, named
    # rest_first_input); None: where the first is unsure the whole average runs
    rest_members: Any = None
    rest_first_input: str | None = None
    # the torque trigger's command model (fdid.torque) and threshold, if any: it reads each IMU
    # sample at the IMU's own rate, beside the windows
    torque: TorqueModel | None = None
    torque_threshold: float | None = None

    def torques(
        self, samples: FlightData, window_end_usec: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
        """The torque trigger's (score, motor, share) each window reads (fdid.torque), and the
        (N, 3) residual it read (zeros where it reads nothing), from the flight's samples at
        the model's rate (:func:`fdid.dataset.at_rate`); None for a bundle without it."""
        if self.torque is None:
            return None
        n = len(window_end_usec)
        if samples.outputs is None:
            z = np.zeros(n)
            return z, z.astype(np.int64), z, np.zeros((n, 3))
        inputs = (samples.values[:, 0:3], samples.values[:, 3:6], samples.outputs)
        r, off = residual_series(self.torque, *inputs, samples.time_usec)
        series = (*read_series(self.torque, r, off), r)
        return tuple(at_windows(samples.time_usec, v, window_end_usec) for v in series)  # type: ignore[return-value]

    @property
    def trim_columns(self) -> list[int]:
        """The motor commands' columns in this bundle's windows (the trim trigger's input)."""
        return command_columns(self.channels)

    def new_commands(self, raw_windows: np.ndarray) -> np.ndarray:
        """(B, window, C) raw windows → (B, stride, 4) the commands of the rows each window
        added to the one before it (fdid.trim)."""
        return new_rows(raw_windows, self.stride, self.trim_columns)

    def trims(self, raw_windows: np.ndarray) -> np.ndarray:
        """(B, window, C) raw windows of one decision, in order → (B,) the trim after each
        (fdid.trim); zeros for a bundle without the trim trigger."""
        if self.trim_threshold is None:
            return np.zeros(len(raw_windows))
        d = self.decision
        return trim_series(
            self.new_commands(raw_windows), d.trim_tau_s, self.rate_hz, d.trim_statistic
        )

    def drops(self, raw_windows: np.ndarray) -> np.ndarray:
        """(B, window, C) raw (not normalised) windows → (B,) thrust drops (fdid.thrust);
        zeros for a bundle without the thrust trigger."""
        if self.thrust_drop is None:
            return np.zeros(len(raw_windows))
        return self.thrust_drop(raw_windows)

    def calm(self, windows: np.ndarray) -> np.ndarray:
        """(B, window, C) normalised windows → (B,) bool: the gate finds them plainly
        normal (never, for a bundle without a gate)."""
        if self.gate_limits is None:
            return np.zeros(len(windows), bool)
        return calm(gate_features(windows), self.gate_limits)

    def decider(self, windows: Callable[[Sequence[Any]], np.ndarray] | None = None) -> Decider:
        """A fresh decision state machine with this bundle's thresholds and settings. With a
        namer, ``windows`` turns the window handles given to ``Decider.step`` into a (B, window,
        C) batch of normalised windows (default: the handles are (1, window, C) arrays)."""
        namer = None
        if self.namer is not None:
            batch = windows or (lambda handles: np.concatenate(list(handles)))
            namer = lambda handles: self.namer_log_probabilities(batch(handles))  # noqa: E731
        return Decider(
            self.threshold,
            self.classes,
            self.decision,
            self.fault_threshold,
            self.slow_threshold,
            namer=namer,
            namer_motors=self.namer_motors,
            thrust_threshold=self.thrust_threshold,
            trim_threshold=self.trim_threshold,
            rate_hz=self.rate_hz,
            torque_threshold=self.torque_threshold,
            torque_directions=(
                None
                if self.torque is None
                else class_directions(self.torque, [c.motors for c in self.classes])
            ),
        )

    def errors(self, windows: np.ndarray) -> np.ndarray:
        """(B, window, C) normalised float32 windows → (B, D) error vectors."""
        return self.detector.run(None, {"x": windows})[0]

    def scores(self, windows: np.ndarray) -> np.ndarray:
        """(B, window, C) normalised windows → (B,) anomaly scores."""
        return self.scorer.score(self.errors(windows))

    def log_probabilities(self, windows: np.ndarray) -> np.ndarray:
        """(B, window, C) normalised windows → (B, n_classes) class log-probabilities."""
        return self.classifier.run(None, {"x": windows})[0]

    def decision_log_probabilities(self, windows: np.ndarray) -> np.ndarray:
        """(B, window, C) normalised windows → (B, n_classes) log-probabilities for the decision
        (the daemon, ``fdid replay``, ``fdid eval``): the classifier's, except that for an
        averaged classifier of K members the first member's alone stand in on the windows it
        finds so surely normal that the average's fault evidence is below every trigger
        threshold whatever the others say (their mean P(no fault) is at least its own / K), so
        that the others run only on the few windows that could trigger. The triggers decide
        exactly as with the average; the class probabilities a cause is named from differ only
        on such windows, which lean to "no fault" either way."""
        if self.first_member is None or self.first_alone_log_none is None:
            return self.log_probabilities(windows)
        first = self.first_member.run(None, {"x": windows})[0]
        unsure = first[:, self.none_index] <= self.first_alone_log_none
        if not unsure.any():
            return first
        if unsure.all():
            return self._average(windows, first)
        first = np.array(first)
        first[unsure] = self._average(np.ascontiguousarray(windows[unsure]), first[unsure])
        return first

    def _average(self, windows: np.ndarray, first: np.ndarray) -> np.ndarray:
        """The whole average's log-probabilities, given its first member's on the same windows:
        the rest of the average fed them, or (a bundle without it) the whole average."""
        if self.rest_members is None:
            return self.log_probabilities(windows)
        feeds = {"x": windows, self.rest_first_input: np.ascontiguousarray(first, np.float32)}
        return self.rest_members.run(None, feeds)[0]

    @cached_property
    def none_index(self) -> int:
        """The "no fault" class's index (found once: the daemon asks on every window)."""
        return next(i for i, c in enumerate(self.classes) if c.kind == "none")

    def namer_log_probabilities(self, windows: np.ndarray) -> np.ndarray:
        """(B, window, C) normalised windows → (B, 4) log-probabilities of ``namer_motors``."""
        return self.namer.run(None, {"x": np.ascontiguousarray(windows, np.float32)})[0]

    def probabilities(self, windows: np.ndarray) -> np.ndarray:
        """(B, window, C) normalised windows → (B, n_classes) class probabilities."""
        return np.exp(self.log_probabilities(windows))


def write_derived_bundle(src: Path, manifest: dict[str, Any], out: Path) -> Bundle:
    """Write ``out`` (replacing a bundle there): ``src``'s network files copied, each checked
    against ``manifest``'s sha256, and ``manifest`` beside them (a bundle with other fitted parts or
    thresholds: ``fdid calibrate``, ``fdid train --thresholds-only BUNDLE``); loaded back as the
    daemon will load it, since a bundle that does not load is no result."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for name, digest in manifest["files"].items():
        shutil.copyfile(Path(src) / name, out / name)
        if sha256_file(out / name) != digest:
            raise BundleError(f"{out / name}: the copy differs from {src}'s file")
    tmp = out / (MANIFEST + ".tmp")
    tmp.write_text(json.dumps(manifest, indent=1) + "\n")
    tmp.replace(out / MANIFEST)
    return load_bundle(out)


def load_bundle(path: str | Path, threads: int = 1, batch: int | None = None) -> Bundle:
    """Read and verify a bundle folder; raises :class:`BundleError` saying what is wrong.

    ``batch`` fixes the models' batch dimension (the daemon's 1: one window at a time), so that
    ONNX Runtime folds the shape arithmetic away; the sessions then take only that batch size.
    """
    d = Path(path)
    mpath = d / MANIFEST
    if not mpath.is_file():
        raise BundleError(f"{d}: no model bundle here ({MANIFEST} missing)")
    try:
        m = json.loads(mpath.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise BundleError(f"{mpath}: unreadable manifest ({e})") from None
    if m.get("format") != FORMAT:
        raise BundleError(f"{mpath}: format {m.get('format')!r}, expected {FORMAT!r}")
    try:
        for name, digest in m["files"].items():
            f = d / name
            if not f.is_file():
                raise BundleError(f"{d}: bundle file {name} is missing")
            if sha256_file(f) != digest:
                raise BundleError(f"{f}: sha256 mismatch: the file is corrupt or was replaced")
        _check_calibration(m, mpath)
        inp = m["input"]
        channels = channel_indices(inp["channels"])
        window, stride, rate = int(inp["window"]), int(inp["stride"]), float(inp["rate_hz"])
        norm = Normaliser.from_dict(m["normalisation"])
        det = m["detector"]
        mean = np.asarray(det["mahalanobis_mean"], np.float64)
        inv_cov = np.asarray(det["mahalanobis_inv_cov"], np.float64)
        known = {f.name for f in fields(DecisionConfig)}
        given = {k: v for k, v in m["decision"].items() if k in known}
        given.setdefault("detector_every", 1)  # bundles from before it scored every window
        decision = DecisionConfig(**given)  # its values are checked by the Decider, below
        classes = tuple(parse_class(c) for c in m["classifier"]["classes"])
        threshold = float(det["threshold"])
        ft = m["classifier"].get("fault_threshold")
        fault_threshold = None if ft is None else float(ft)
        st = m["classifier"].get("slow_threshold")
        slow_threshold = None if st is None else float(st)
        tt = m["classifier"].get("thrust_threshold") if decision.thrust_trigger else None
        thrust_threshold = None if tt is None else float(tt)
        if decision.thrust_trigger and thrust_threshold is None:
            raise BundleError(f"{mpath}: the thrust trigger is on but has no thrust_threshold")
        rt = m["classifier"].get("trim_threshold") if decision.trim_trigger else None
        trim_threshold = None if rt is None else float(rt)
        if decision.trim_trigger and trim_threshold is None:
            raise BundleError(f"{mpath}: the trim trigger is on but has no trim_threshold")
        tq = m.get("torque")
        torque = None if tq is None else TorqueModel.from_dict(tq["model"])
        torque_threshold = None if tq is None else float(tq["threshold"])
        nm = m.get("namer")
        namer_motors = tuple(int(k) for k in nm["motors"]) if nm is not None else ()
        namer_file = nm["file"] if nm is not None else None
        gate = m["classifier"].get("gate")
        gate_limits = None if gate is None else np.asarray(gate["limits"], np.float64)
        if gate is not None and gate.get("features") != GATE_FEATURES:
            raise BundleError(
                f"{mpath}: the model gate's features are {gate.get('features')!r}; this "
                f"fdid computes {GATE_FEATURES!r}"
            )
    except BundleError:
        raise
    except (KeyError, TypeError, ValueError) as e:
        raise BundleError(f"{mpath}: incomplete or invalid manifest ({e!r})") from None
    c = len(channels)
    if norm.mean.shape != (c,) or norm.std.shape != (c,):
        raise BundleError(f"{mpath}: normalisation has the wrong number of channels")
    if gate_limits is not None and gate_limits.shape != (N_FEATURES * c,):
        raise BundleError(f"{mpath}: the model gate needs {N_FEATURES * c} limits")
    if gate_limits is not None and fault_threshold is None:
        raise BundleError(f"{mpath}: a model gate needs the classifier trigger")
    thrust_drop = None
    if thrust_threshold is not None:
        try:
            thrust_drop = WindowDrop(decision.thrust_drop(), channels, window, rate)
        except ValueError as e:
            raise BundleError(f"{mpath}: thrust trigger: {e}") from None
    if trim_threshold is not None:
        try:
            command_columns(channels)
        except ValueError:
            raise BundleError(
                f"{mpath}: the trim trigger needs the four motor outputs as channels"
            ) from None
        if decision.trim_statistic not in TRIM_STATISTICS:
            raise BundleError(
                f"{mpath}: unknown trim statistic {decision.trim_statistic!r} (this fdid "
                f"reads {', '.join(TRIM_STATISTICS)}): a bundle from a newer fdid?"
            )
    if torque is not None:
        if "outputs" not in (m["input"].get("inputs") or []):
            raise BundleError(f"{mpath}: the torque trigger needs the motor outputs as an input")
        if not torque_threshold > 0:
            raise BundleError(f"{mpath}: the torque trigger needs a positive threshold")
    if reads_hover(channels):
        made = ((m["input"].get("outputs") or {}).get("hover")) or {}
        ours = HoverConfig().as_dict()
        if made != ours:
            raise BundleError(
                f"{mpath}: its models read the commands less a hover estimate made as {made}; "
                f"this fdid makes it as {ours} (fdid.hover)"
            )
    if inv_cov.shape != (len(mean), len(mean)):
        raise BundleError(f"{mpath}: Mahalanobis mean and inverse covariance disagree in shape")
    detector = _session(d / m["detector"]["file"], threads, batch)
    classifier = _session(d / m["classifier"]["file"], threads, batch)
    probe = np.zeros((1, window, c), np.float32)
    try:
        e = detector.run(None, {"x": probe})[0]
        p = classifier.run(None, {"x": probe})[0]
    except Exception as ex:
        raise BundleError(f"{d}: the models do not accept ({window}, {c}) windows: {ex}") from None
    if e.shape != (1, len(mean)):
        raise BundleError(f"{d}: detector gives {e.shape[1:]} errors, manifest says {len(mean)}")
    if p.shape != (1, len(classes)):
        raise BundleError(
            f"{d}: classifier gives {p.shape[1:]} classes, manifest lists {len(classes)}"
        )
    first_member, first_alone, rest_members, rest_first_input = None, None, None, None
    fm = m["classifier"].get("first_member")
    if fm is not None:
        try:
            first_file, k = fm["file"], int(fm["members"])
        except (KeyError, TypeError, ValueError) as e:
            raise BundleError(f"{mpath}: invalid classifier.first_member ({e!r})") from None
        if first_file not in m["files"]:
            raise BundleError(f"{mpath}: the first member's file {first_file} has no sha256")
        first_member = _session(d / first_file, threads, batch)
        try:
            p1 = first_member.run(None, {"x": probe})[0]
        except Exception as ex:
            raise BundleError(f"{d}: the first member does not accept the windows: {ex}") from None
        if p1.shape != p.shape:
            raise BundleError(
                f"{d}: the first member gives {p1.shape[1:]} classes, the classifier {p.shape[1:]}"
            )
        lows = [t for t in (fault_threshold, slow_threshold) if t is not None]
        if decision.thrust_trigger:
            lows.append(decision.thrust_evidence)
        first_alone = first_alone_log_none(k, min(lows)) if lows else None
        rest_members, rest_first_input = _rest_members(fm, m, d, threads, batch, probe, p1, p)
    namer = None
    if namer_file is not None:
        partial_motors = {c.motors for c in classes if c.kind == "partial"}
        if namer_file not in m["files"]:
            raise BundleError(f"{mpath}: the namer's file {namer_file} has no sha256 under files")
        if not namer_motors or any((k,) not in partial_motors for k in namer_motors):
            raise BundleError(f"{mpath}: the namer's motors {namer_motors} are not partial classes")
        namer = _session(d / namer_file, threads)  # any batch: it runs on a span, at events
        try:
            q = namer.run(None, {"x": probe})[0]
        except Exception as ex:
            raise BundleError(
                f"{d}: the namer does not accept ({window}, {c}) windows: {ex}"
            ) from None
        if q.shape != (1, len(namer_motors)):
            raise BundleError(
                f"{d}: namer gives {q.shape[1:]} outputs, manifest lists {len(namer_motors)} motors"
            )
    bundle = Bundle(
        d,
        m,
        rate,
        window,
        stride,
        channels,
        norm,
        Mahalanobis.from_params(mean, inv_cov),
        threshold,
        decision,
        classes,
        detector,
        classifier,
        fault_threshold,
        slow_threshold,
        namer,
        namer_motors,
        gate_limits,
        thrust_threshold,
        thrust_drop,
        trim_threshold,
        first_member,
        first_alone,
        rest_members,
        rest_first_input,
        torque,
        torque_threshold,
    )
    try:
        bundle.decider()
    except ValueError as e:
        raise BundleError(f"{mpath}: decision settings: {e}") from None
    return bundle


def _rest_members(
    fm: dict[str, Any],
    m: dict[str, Any],
    d: Path,
    threads: int,
    batch: int | None,
    probe: np.ndarray,
    p_first: np.ndarray,
    p_whole: np.ndarray,
) -> tuple[Any, str | None]:
    """The session of ``classifier.first_member.rest`` and the name of its first-member input,
    checked to give the whole average's output on the probe; (None, None) where there is none."""
    rest, mpath = fm.get("rest"), d / MANIFEST
    if rest is None:
        return None, None
    try:
        rest_file, first_input = str(rest["file"]), str(rest["first_input"])
    except (KeyError, TypeError) as e:
        raise BundleError(f"{mpath}: invalid classifier.first_member.rest ({e!r})") from None
    if rest_file not in m["files"]:
        raise BundleError(f"{mpath}: the rest of the average's file {rest_file} has no sha256")
    session = _session(d / rest_file, threads, batch)
    try:
        got = session.run(None, {"x": probe, first_input: p_first})[0]
    except Exception as ex:
        raise BundleError(
            f"{d}: the rest of the average does not take the windows and the first member's "
            f"output {first_input!r}: {ex}"
        ) from None
    if got.shape != p_whole.shape or not np.allclose(got, p_whole, rtol=0, atol=1e-5):
        raise BundleError(f"{d}: the rest of the average, fed the first member, is not the average")
    return session, first_input


def first_alone_log_none(members: int, evidence: float, margin: float = 1e-3) -> float | None:
    """The log P(no fault) above which an average of ``members`` classifiers has fault evidence
    below ``evidence`` whatever the others give: its mean P(no fault) is at least the first's
    P / K, so evidence < log(K / P - 1), and that is at most ``evidence`` - ``margin`` for
    P >= K / (1 + exp(evidence - margin)). None where no P <= 1 is so sure (a low threshold)."""
    t = evidence - margin
    if members < 1 or t <= np.log(max(members - 1, 1e-300)):
        return None
    return float(np.log(members) - np.logaddexp(0.0, t))


def _check_calibration(m: dict[str, Any], mpath: Path) -> None:
    """A calibrated bundle (``fdid calibrate``) runs its base bundle's networks: refused when
    they are not the files it was calibrated with (a base bundle changed under it)."""
    cal = m.get("calibration")
    if cal is None:
        return
    base = (cal.get("base") or {}).get("files")
    if base != m["files"]:
        raise BundleError(
            f"{mpath}: calibrated on the base bundle {cal.get('base', {}).get('path')!r}, whose "
            "networks were other files than these (a changed base): calibrate again"
        )


def session_options(threads: int, batch: int | None = None) -> Any:
    """ONNX Runtime options as the daemon uses them: ``threads`` intra-op threads, sequential,
    no spinning; ``batch`` fixes the free batch dimension."""
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = max(1, threads)  # 1: no thread pool, all in the caller's thread
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    # with more threads, idle pool threads would spin between the daemon's 50 windows a second
    so.add_session_config_entry("session.intra_op.allow_spinning", "0")
    so.add_session_config_entry("session.inter_op.allow_spinning", "0")
    so.log_severity_level = 3
    if batch is not None:
        so.add_free_dimension_override_by_name("batch", batch)
    return so


def _session(path: Path, threads: int, batch: int | None = None) -> Any:
    import onnxruntime as ort

    so = session_options(threads, batch)
    try:
        return ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])
    except Exception as e:
        raise BundleError(f"{path}: not a loadable ONNX model ({str(e).splitlines()[0]})") from None
