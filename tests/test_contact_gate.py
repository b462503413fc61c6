"""The window's contact gate against the truth's contacts."""

def test_the_gate_scores_of_the_short_walk(estimates):
    """On the 6 s simulated walk the window's feet-down state against the truth's contacts:
    it keeps rejecting swinging feet (precision) and finds most stance frames (recall)."""
    from fgposer.estimator.results import metrics

    recording, (_, fixed_lag) = estimates
    scores = metrics(fixed_lag, recording)["contact"]
    print(scores)
    assert scores["precision"] >= 0.9
    assert scores["recall"] >= 0.8
