"""The SITL campaign's flights are drawn from its seed (fdid.bench.sitl_campaign): the same
seed, the same flights; every kind the evaluation needs is there."""

from __future__ import annotations

from collections import Counter

import pytest

from fdid.bench.sitl_campaign import draw


def test_flights_are_drawn_from_the_seed_and_cover_every_kind():
    a = [draw(k, 5000) for k in range(120)]
    assert a == [draw(k, 5000) for k in range(120)]
    assert a != [draw(k, 5001) for k in range(120)]
    kinds = Counter(s.kind for s in a)
    assert kinds["none"] > 25 and kinds["prop_loss"] > 40 and kinds["partial"] > 10
    sizes = Counter(len(s.motors) for s in a if s.kind == "prop_loss")
    assert set(sizes) == {1, 2, 3}
    for s in a:
        assert all(1 <= m <= 4 for m in s.motors) and len(set(s.motors)) == len(s.motors)
        assert 0 <= s.wind_ms <= 6 and (s.kind != "partial" or 0.2 <= s.thrust_factor <= 0.8)
        assert s.hover_s >= (90 if s.kind == "none" else 4)


def test_a_campaign_of_some_kinds_takes_the_seeds_draws_of_those_kinds():
    from fdid.bench.sitl_campaign import drawn, main

    normal = drawn(12, 5100, {"none"})
    assert len(normal) == 12 and {s.kind for s in normal} == {"none"}
    assert normal == [draw(s.index, 5100) for s in normal]  # the same flight as unfiltered
    assert [s.index for s in drawn(12, 5100, {"none", "prop_loss", "partial"})] == list(range(12))
    assert (
        main(["--flights", "1", "--out", "/nonexistent/x", "--seed", "1", "--kinds", "wrong"]) == 2
    )


def test_the_campaign_is_also_a_subcommand_of_the_sitl_bench(capsys):
    """``python -m fdid.bench.sitl campaign ...`` (the issue's spelling) runs the same parser."""
    from fdid.bench.sitl import main

    bad = ["campaign", "--flights", "1", "--out", "/nonexistent/x", "--seed", "1"]
    assert main([*bad, "--kinds", "wrong"]) == 2
    assert "--kinds: choose from" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["campaign", "--help"])
    assert "python -m fdid.bench.sitl campaign" in capsys.readouterr().out
