"""Named serve distributions of the pitcher: the rally-like one covers the real rallies' ranges (issue 15)."""
import numpy as np
import pytest

from playback.ball import NET_X, Pitcher, StereoTracker, incoming_flights


@pytest.fixture(scope="module")
def rally_serves():
    pitcher = Pitcher.named("rally")
    serves = pitcher.serve(60, seed=4)
    return serves, serves.fly(1.5, dt=2e-3)


def test_rally_serves_match_the_real_rallies(rally_serves):
    serves, fl = rally_serves
    assert len(serves) == 60
    tb, pb = fl.first_bounce(0.0, NET_X)
    assert np.isfinite(tb).all()                                  # every serve bounces on the receiver's half
    first = [np.flatnonzero((fl.bounces["ball"] == i) & (fl.bounces["t"] == tb[i]))[0] for i in range(60)]
    speed = np.linalg.norm(fl.bounces["v_in"][first], axis=1)
    assert 3.0 <= speed.min() and speed.max() <= 11.0 and np.ptp(speed) > 4.0
    over_net = np.linalg.norm(fl.crossing(NET_X)[2], axis=1)
    assert 3.0 <= over_net.min() and over_net.max() <= 12.0 and over_net.max() > 9.0
    assert 0.2 < np.mean(serves.topspin < 0) < 0.5                # topspin and backspin
    assert (serves.p0[:, 0] > 2.74).all()                         # hit behind the far end line
    np.testing.assert_allclose(pb[:, :2], serves.bounce_target, atol=2e-3)   # the drawn bounce is flown
    # a plane over the table and one 1 m behind are reached 20-455 ms after the bounce by most serves
    for x in (0.0, -1.0):
        t, _, _ = fl.crossing(x, after=tb)
        ok = np.isfinite(t)
        assert ok.mean() > 0.5 and (t[ok] - tb[ok]).min() > 0.02
    assert (fl.crossing(0.0, after=tb)[0] - tb).min() < 0.455


def test_named_distributions_and_errors():
    assert Pitcher.named("nominal") == Pitcher()
    assert "backspin" in Pitcher.named("rally").describe()
    with pytest.raises(ValueError, match="unknown serve distribution"):
        Pitcher.named("fast")


def test_rally_serves_feed_the_tracker(rally_serves):
    serves, _ = rally_serves
    sub = serves.subset(slice(0, 3))
    fl = sub.fly(1.2, dt=1e-3)
    ob = StereoTracker().observe(fl, np.full(3, 1.0), seed=1)
    assert ob.valid().any(axis=1).all()


def test_incoming_flights_from_a_pitcher():
    fs = incoming_flights(6, seed=3, pitcher=Pitcher.named("rally"))
    assert len(fs) == 6 and ((fs.t_cross - fs.t_bounce) >= 0.02).all()
