"""The decision state machine (fdid.decision.Decider): debounced trigger, identification by the
classifier, one alert per event, revision within the horizon, clear, veto and persistence."""

import numpy as np
import pytest

from fdid.classes import DEFAULT_CLASSES, parse_class
from fdid.decision import Decider, DecisionConfig

THR = 3.0
T0 = 10_000_000
STEP = 100_000  # stride 10 at 100 Hz: one window every 100 ms
CFG = DecisionConfig(
    debounce_n=2,
    debounce_m=3,
    min_confidence=0.7,
    veto_confidence=0.9,
    persist_windows=10,
    identify_horizon_s=0.5,
    clear_windows=20,
)


def _probs(name: str, p: float = 0.95) -> np.ndarray:
    i = DEFAULT_CLASSES.index(parse_class(name))
    out = np.full(len(DEFAULT_CLASSES), (1.0 - p) / (len(DEFAULT_CLASSES) - 1))
    out[i] = p
    return out


def _uniform() -> np.ndarray:
    return np.full(len(DEFAULT_CLASSES), 1.0 / len(DEFAULT_CLASSES))


class Classifier:
    """A stand-in classifier: ``verdict(i)`` gives the probabilities at window i; counts calls."""

    def __init__(self, verdict):
        self.verdict = verdict
        self.calls: list[int] = []

    def at(self, i: int):
        def classify() -> np.ndarray:
            self.calls.append(i)
            return np.log(self.verdict(i))  # the classifier gives log-probabilities

        return classify


def _run(scores, clf: Classifier, cfg: DecisionConfig = CFG):
    dec = Decider(THR, DEFAULT_CLASSES, cfg)
    events = []
    for i, s in enumerate(scores):
        for e in dec.step(T0 + i * STEP, float(s), clf.at(i)):
            events.append((i, e))
    return dec, events


def _scores(n: int, above: range | list[int], high: float = 8.0) -> np.ndarray:
    s = np.full(n, 1.0)
    s[list(above)] = high
    return s


def test_constant_sub_threshold_score_gives_no_events_and_no_classifier_calls():
    clf = Classifier(lambda i: _probs("M1+3"))
    dec, events = _run(np.full(500, THR - 0.01), clf)
    assert events == []
    assert clf.calls == []
    assert dec.state == "normal"


def test_a_single_window_above_is_debounced_away():
    clf = Classifier(lambda i: _probs("M1+3"))
    _, events = _run(_scores(200, [50, 100, 150]), clf)
    assert events == []
    assert clf.calls == []


def test_identified_prop_loss_alerts_once_at_the_debounced_trigger():
    k = 40
    clf = Classifier(lambda i: _probs("M1+3"))
    dec, events = _run(_scores(120, range(k, 120)), clf)
    assert clf.calls and min(clf.calls) == k + CFG.debounce_n - 1  # not called while normal
    assert len(events) == 1  # one alert while the anomaly persists
    i, e = events[0]
    assert i == k + CFG.debounce_n - 1
    assert e.event == "fault" and e.kind == "prop_loss"
    assert e.motors == (1, 3) and e.motor_text == "M1+3"
    assert e.time_usec == T0 + i * STEP
    assert e.onset_time_usec == T0 + k * STEP  # the first window above the threshold
    assert e.score == 8.0 and e.threshold == THR
    assert e.confidence == pytest.approx(0.95)
    assert dec.state == "alert"
    # the classifier runs only within the identification horizon after the trigger
    horizon = int(CFG.identify_horizon_s * 1e6 // STEP)
    assert max(clf.calls) == k + CFG.debounce_n - 1 + horizon


def test_debounce_n_of_m_with_gaps():
    # above at 40 and 42 only: 2 of the last 3 at window 42
    clf = Classifier(lambda i: _probs("M2"))
    _, events = _run(_scores(100, [40, 42]), clf)
    assert [(i, e.event, e.motors) for i, e in events] == [
        (42, "fault", (2,)),
        (43 + CFG.clear_windows - 1, "clear", ()),
    ]


def test_identification_change_within_the_horizon_gives_one_updated_fault():
    k = 30
    trig = k + 1
    # the classifier first says M1, then (from the window after the trigger) firmly M1+3
    clf = Classifier(lambda i: _probs("M1", 0.8) if i <= trig else _probs("M1+3", 0.99))
    _, events = _run(_scores(150, range(k, 150)), clf)
    assert [e.event for _, e in events] == ["fault", "fault"]
    (i1, e1), (i2, e2) = events
    assert i1 == trig and e1.motors == (1,)
    assert e2.motors == (1, 3) and e2.kind == "prop_loss"
    assert e2.time_usec - e1.onset_time_usec <= CFG.identify_horizon_s * 1e6
    assert e2.onset_time_usec == e1.onset_time_usec == T0 + k * STEP
    assert trig < i2 <= trig + 5


def test_identification_is_not_revised_after_the_horizon():
    k = 30
    trig = k + 1
    clf = Classifier(lambda i: _probs("M1") if i <= trig + 6 else _probs("M1+3", 1.0))
    _, events = _run(_scores(150, range(k, 150)), clf)
    assert [(e.event, e.motors) for _, e in events] == [("fault", (1,))]


def test_clear_after_clear_windows_back_under_the_threshold():
    k, end = 40, 80  # above in [40, 80)
    clf = Classifier(lambda i: _probs("M4"))
    dec, events = _run(_scores(200, range(k, end)), clf)
    assert [e.event for _, e in events] == ["fault", "clear"]
    i_clear, clear = events[1]
    # the debounce still fires at window 80 (2 of 78..80 above): the first normal window is 81
    assert i_clear == end + 1 + CFG.clear_windows - 1
    assert clear.kind is None and clear.motors == () and clear.confidence is None
    assert clear.onset_time_usec == T0 + k * STEP
    assert dec.state == "normal"


def test_a_new_fault_after_clear_alerts_again():
    clf = Classifier(lambda i: _probs("M2") if i < 150 else _probs("M3"))
    _, events = _run(_scores(300, [*range(40, 60), *range(200, 230)]), clf)
    assert [(i, e.event, e.motors) for i, e in events] == [
        (41, "fault", (2,)),
        (59 + 2 + CFG.clear_windows - 1, "clear", ()),
        (201, "fault", (3,)),
        (229 + 2 + CFG.clear_windows - 1, "clear", ()),
    ]
    assert events[2][1].onset_time_usec == T0 + 200 * STEP


def test_a_brief_trigger_vetoed_by_a_confident_none_gives_no_event():
    clf = Classifier(lambda i: _probs("none", 0.95))
    dec, events = _run(_scores(200, [50, 51, 52]), clf)
    assert events == []
    assert clf.calls  # the classifier was asked, and said "no fault"
    assert dec.state == "normal"  # back to normal after clear_windows, without a "clear" event


def test_a_vetoed_but_persistent_anomaly_becomes_unknown():
    k = 50
    clf = Classifier(lambda i: _probs("none", 0.95))
    _, events = _run(_scores(200, range(k, 200)), clf)
    assert len(events) == 1
    i, e = events[0]
    trig = k + CFG.debounce_n - 1
    assert i == trig + CFG.persist_windows - 1
    assert e.event == "anomaly" and e.kind == "unknown" and e.motors == ()
    assert e.onset_time_usec == T0 + k * STEP


def test_an_unsure_classifier_gives_an_unknown_anomaly_after_the_horizon():
    k = 50
    clf = Classifier(lambda i: _uniform())
    _, events = _run(_scores(200, range(k, 200)), clf)
    assert len(events) == 1
    i, e = events[0]
    trig = k + 1
    horizon = int(CFG.identify_horizon_s * 1e6 // STEP)
    assert i == trig + horizon + 1  # the first window past the horizon
    assert e.event == "anomaly" and e.kind == "unknown"
    assert e.confidence == pytest.approx(1.0 / len(DEFAULT_CLASSES))


def test_reset_forgets_a_pending_trigger():
    clf = Classifier(lambda i: _probs("M1"))
    dec = Decider(THR, DEFAULT_CLASSES, CFG)
    assert dec.step(T0, 8.0, clf.at(0)) == []
    dec.reset()
    assert dec.step(T0 + STEP, 8.0, clf.at(1)) == []  # only one of the last 3 above
    assert clf.calls == []


def test_fault_evidence_for_one_window_equals_the_batch_form_and_the_definition():
    from fdid.decision import fault_evidence, fault_evidence_batch

    rng = np.random.default_rng(1)
    probs = rng.dirichlet(np.ones(len(DEFAULT_CLASSES)), size=40)
    probs[0] = 1e-15  # a confident fault: the log form keeps it finite and ordered
    probs[0, 3] = 1.0 - 1e-15 * (len(DEFAULT_CLASSES) - 1)
    logp = np.log(probs)
    batch = fault_evidence_batch(logp, 0)
    single = np.array([fault_evidence(row, 0) for row in logp])
    np.testing.assert_allclose(single, batch, rtol=1e-12, atol=1e-12)
    want = np.log(1.0 - probs[1:, 0]) - np.log(probs[1:, 0])
    np.testing.assert_allclose(batch[1:], want, rtol=1e-9)
    assert batch[0] > 30.0  # log(1/1e-15) ≈ 34.5, far beyond a clipped probability's 20.7


def test_skipped_autoencoder_windows_leave_its_debounce_as_it_was():
    # detector_every=2: the autoencoder scores the even windows only (None on the odd ones);
    # its 2 of 3 then counts scored windows, so above at 40 and 44 (scored 20 and 22 of them)
    # fires at 44, and the event reports the latest score, not a skipped window's
    cfg = DecisionConfig(**{**CFG.__dict__, "detector_every": 2})
    clf = Classifier(lambda i: _probs("M2"))
    dec = Decider(THR, DEFAULT_CLASSES, cfg)
    scores = _scores(100, [40, 44])
    events = []
    for i, s in enumerate(scores):
        for e in dec.step(T0 + i * STEP, float(s) if i % 2 == 0 else None, clf.at(i)):
            events.append((i, e))
    assert [(i, e.event) for i, e in events][:1] == [(44, "fault")]
    assert events[0][1].score == 8.0
    assert events[0][1].onset_time_usec == T0 + 40 * STEP
    # every window scored, the same two windows would be 4 apart: 1 of 3, no alert
    _, plain = _run(scores, Classifier(lambda i: _probs("M2")))
    assert plain == []


def test_detector_every_must_be_positive():
    with pytest.raises(ValueError, match="detector_every"):
        Decider(THR, DEFAULT_CLASSES, DecisionConfig(detector_every=0))


def _evidence_probs(evidence: float, fault: str = "M4") -> np.ndarray:
    """Class probabilities whose fault evidence log P(fault) - log P(none) is ``evidence``."""
    p_fault = 1.0 / (1.0 + np.exp(-evidence))
    out = np.full(len(DEFAULT_CLASSES), 1e-300)
    out[0] = 1.0 - p_fault
    out[DEFAULT_CLASSES.index(parse_class(fault))] = p_fault
    return out


def _run_evidence(
    evidence: np.ndarray, slow: float | None, fault_at=lambda i: "M4", namer=None, **cfg_kw
):
    """Windows of the given fault evidence for the class ``fault_at(i)`` (default M4); with a
    ``namer`` (window indices → (B, 4) log-probabilities of motors 1-4), the window handles are
    the indices."""
    cfg = DecisionConfig(**{**CFG.__dict__, "fault_debounce_n": 3, "fault_debounce_m": 3, **cfg_kw})
    motors = (1, 2, 3, 4) if namer else ()
    dec = Decider(THR, DEFAULT_CLASSES, cfg, 9.0, slow, namer=namer, namer_motors=motors)
    events = []
    for i, ev in enumerate(evidence):
        probs = _evidence_probs(ev, fault_at(i))
        for e in dec.step(T0 + i * STEP, 1.0, lambda p=probs: np.log(p), i):
            events.append((i, e))
    return events


def test_the_slow_trigger_fires_on_moderate_evidence_that_persists():
    # evidence 6 (under the fast trigger's 9, over the slow one's 5) from window 30 on:
    # the slow trigger's 6 of 8 fires at window 35; the fast one alone never would
    ev = np.full(80, -3.0)
    ev[30:] = 6.0
    events = _run_evidence(ev, slow=5.0)
    assert [(i, e.event, e.motors) for i, e in events] == [(35, "fault", (4,))]
    assert events[0][1].onset_time_usec == T0 + 30 * STEP
    assert _run_evidence(ev, slow=None) == []
    # 5 windows of it (a hard manoeuvre's moment) are not enough; 6 of the last 8 are
    brief = np.full(80, -3.0)
    brief[30:35] = 6.0
    assert _run_evidence(brief, slow=5.0) == []
    broken = np.full(80, -3.0)
    broken[[30, 31, 33, 34, 36, 37]] = 6.0
    got = [(i, e.event) for i, e in _run_evidence(broken, slow=5.0)]
    assert got == [(37, "fault"), (37 + CFG.clear_windows, "clear")]


def test_a_slow_trigger_needs_the_fast_one_and_a_valid_debounce():
    with pytest.raises(ValueError, match="slow trigger"):
        Decider(THR, DEFAULT_CLASSES, CFG, fault_threshold=None, slow_threshold=5.0)
    bad = DecisionConfig(slow_debounce_n=9, slow_debounce_m=8)
    with pytest.raises(ValueError, match="slow trigger"):
        Decider(THR, DEFAULT_CLASSES, bad, fault_threshold=9.0, slow_threshold=5.0)


def test_a_partial_loss_is_named_from_the_first_windows_of_its_evidence_run():
    # moderate evidence from window 30 on: the classifier says P3 for its first two windows,
    # then drifts to P1; the slow trigger fires at window 35, when the latest windows say P1
    ev = np.full(80, -3.0)
    ev[30:] = 6.0
    drift = lambda i: "P3" if i < 32 else "P1"  # noqa: E731
    span = {"partial_span_s": 0.15}  # windows 30 and 31
    got = [(i, e.event, e.kind, e.motors) for i, e in _run_evidence(ev, 5.0, drift, **span)]
    assert got[0] == (35, "fault", "partial", (3,))
    assert all(m == (3,) for _, _, _, m in got if m)  # not revised to the drifted motor
    off = {"partial_span_s": 0.0}
    got = [(i, e.event, e.kind, e.motors) for i, e in _run_evidence(ev, 5.0, drift, **off)]
    assert got[0] == (35, "fault", "partial", (1,))
    # a propeller loss is named as before, whatever its first windows said
    loss = lambda i: "P3" if i < 32 else "M1"  # noqa: E731
    got = [(i, e.event, e.kind, e.motors) for i, e in _run_evidence(ev, 5.0, loss, **span)]
    assert got[0] == (35, "fault", "prop_loss", (1,))
    with pytest.raises(ValueError, match="partial_span_s"):
        Decider(THR, DEFAULT_CLASSES, DecisionConfig(partial_span_s=-1.0))


def test_a_namer_names_a_partial_loss_from_the_span_once():
    # as above (the classifier: P3 then P1), but a namer that says motor 2 on the run's first
    # windows and motor 4 on every later one: the alert names P2, asked about windows 30-31 once
    ev = np.full(80, -3.0)
    ev[30:] = 6.0
    drift = lambda i: "P3" if i < 32 else "P1"  # noqa: E731
    calls: list[list[int]] = []

    def namer(handles):
        calls.append(list(handles))
        early, late = [0.05, 0.85, 0.05, 0.05], [0.1, 0.1, 0.1, 0.7]
        return np.log([early if i < 32 else late for i in handles])

    got = [(i, e.event, e.kind, e.motors) for i, e in _run_evidence(ev, 5.0, drift, namer)]
    assert got[0] == (35, "fault", "partial", (2,))
    assert all(m == (2,) for _, _, _, m in got if m)
    assert calls == [[30, 31]]
    # a propeller loss does not ask it; nor does a partial loss when the rule is off
    calls.clear()
    loss = lambda i: "P3" if i < 32 else "M1"  # noqa: E731
    got = [(i, e.event, e.kind, e.motors) for i, e in _run_evidence(ev, 5.0, loss, namer)]
    assert got[0] == (35, "fault", "prop_loss", (1,)) and calls == []
    off = _run_evidence(ev, 5.0, drift, namer, partial_span_s=0.0)
    assert off[0][1].motors == (1,) and calls == []
    # the motors it names must be partial-loss classes
    with pytest.raises(ValueError, match="namer"):
        Decider(THR, DEFAULT_CLASSES, CFG, 9.0, 5.0, namer=namer, namer_motors=(1, 5))


@pytest.mark.parametrize(
    ("later", "keep", "revised"),
    [
        ("M3+4", False, (3, 4)),  # today's default: the latest windows win
        ("M3+4", True, None),  # kept: M1+2's motors would be dropped
        ("M1+2+3", True, (1, 2, 3)),  # more motors lost: revised
        ("P1", True, (1,)),  # a partial loss of a motor named: revised
        ("P3", True, None),  # of another motor: kept
    ],
)
def test_a_revision_keeps_the_motors_already_named_lost_when_asked(later, keep, revised):
    _check_revision(later, {"revise_keeps_motors": keep}, revised)


@pytest.mark.parametrize(
    ("first", "later", "to_partial", "revised"),
    [
        ("M1", "P1", True, (1,)),  # today's default: revised to the partial loss
        ("M1", "P1", False, None),  # kept: the full loss of M1 stays named
        ("M1", "P3", False, (3,)),  # a partial loss of another motor: revised as before
        ("M1", "M1+2+3", False, (1, 2, 3)),  # more motors lost: revised
        ("M1+2", "P1", False, (1,)),  # a loss of several: may become a partial loss of one
    ],
)
def test_a_full_loss_is_not_revised_to_a_partial_loss_of_its_motor_when_asked(
    first, later, to_partial, revised
):
    _check_revision(later, {"revise_loss_to_partial": to_partial}, revised, first)


def test_both_revision_rules_together_keep_what_either_keeps():
    both = {"revise_loss_to_partial": False, "revise_keeps_motors": True}
    _check_revision("P1", both, None, "M1")  # the loss of M1 kept (revise_loss_to_partial)
    _check_revision("P3", both, None, "M1+2")  # another motor's partial kept (keeps_motors)
    _check_revision("P1", both, (1,), "M1+2")  # a partial of one of them: revised


def _check_revision(
    later: str, settings: dict, revised: tuple[int, ...] | None, first: str = "M1+2"
) -> None:
    """``first`` named, then the classifier says ``later``: revised to ``revised`` (None:
    kept). ``revise_keeps_motors``: a propeller does not come back, so a full loss already
    named is revised only to a full loss of the same motors and more, or to a partial loss of
    one; ``revise_loss_to_partial`` off: never to a partial loss of one of them."""
    k = 30
    trig = k + 1
    clf = Classifier(lambda i: _probs(first, 0.95) if i <= trig + 1 else _probs(later, 0.99))
    cfg = DecisionConfig(**{**CFG.__dict__, **settings})
    _, events = _run(_scores(150, range(k, 150)), clf, cfg)
    faults = [e for _, e in events if e.event == "fault"]
    assert faults[0].motors == parse_class(first).motors
    if revised is None:
        assert len(faults) == 1
    else:
        assert len(faults) == 2 and faults[1].motors == revised


def _named_sequence(later_p: float, **cfg_changes) -> list[tuple[int, tuple[int, ...]]]:
    """M1 named at 0.65 at the trigger (window 31), then from window 32 M1+3+4 at ``later_p``."""
    k = 30
    cfg = DecisionConfig(**{**CFG.__dict__, "min_confidence": 0.6, **cfg_changes})
    clf = Classifier(lambda i: _probs("M1", 0.65) if i < k + 2 else _probs("M1+3+4", later_p))
    _, events = _run(_scores(150, range(k, 150)), clf, cfg)
    return [(i, e.motors) for i, e in events if e.event == "fault"]


def test_a_revision_waits_for_revise_confidence_while_the_first_name_needs_min_confidence():
    # without it a revision needs min_confidence only: the later class at 0.65 revises
    assert [m for _, m in _named_sequence(0.65)] == [(1,), (1, 3, 4)]
    # with 0.8: the first name still comes at 0.65 (no later), the revision at 0.65 never does
    kept = _named_sequence(0.65, revise_confidence=0.8)
    assert kept == _named_sequence(0.65)[:1]
    # ... and a surer later class does revise
    assert [m for _, m in _named_sequence(0.99, revise_confidence=0.8)] == [(1,), (1, 3, 4)]
    with pytest.raises(ValueError, match="revise_confidence"):
        Decider(THR, DEFAULT_CLASSES, DecisionConfig(revise_confidence=1.5))
    with pytest.raises(ValueError, match="revise_confidence"):
        Decider(THR, DEFAULT_CLASSES, DecisionConfig(revise_confidence="0.7"))
