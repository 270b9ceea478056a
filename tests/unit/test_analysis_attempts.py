"""A condition re-run after a crash leaves two attempts' ratings: only the completed attempt counts."""

from __future__ import annotations

import hashlib

from analysis.load import load_sessions
from experiment.storage.session import Session, StudyTree

PROTOCOL = "experiment: exp2\n"  # the copy stored in session.json (conditions are given explicitly)


def test_only_the_completed_attempt_counts(tmp_path):
    tree = StudyTree(tmp_path / "study", pilot=False)
    conds = [{"id": c, "force_N": f} for c, f in zip("abcd", (6.25, 12.5, 25.0, 250.0), strict=True)]
    sha = hashlib.sha256(PROTOCOL.encode()).hexdigest()
    s = Session.create(tree, "P01", "exp2", PROTOCOL, sha, {"order": list("abcd")}, conditions=conds)
    items = ("anxious_relaxed", "agitated_calm", "quiescent_surprised")
    for c in "abcd":
        s.start_condition(c)
        if c == "b":  # first attempt of b: rated, then the process "died" before the condition was finished
            for it in items:
                s.rating(c, "godspeed_v", it, 1)
            s.release()
            s = Session.resume(tree, "P01", "exp2")
            s.start_condition(c)
        for it in items:  # the runner's order: ratings, then the condition is finished (its BIDS files written)
            s.rating(c, "godspeed_v", it, 4)
        s.rating(c, "comfort_continuum", "comfort", 10)
        s.finish_condition(c, "completed")
    s.close("completed")
    study = load_sessions(tmp_path / "study", "exp2")
    b = study.ratings[study.ratings["condition"] == "b"]
    assert len(b) == 1 and float(b["anxious_relaxed"].iloc[0]) == 4.0
