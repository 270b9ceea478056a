"""Cross-check against R (aov with Error(), mauchly.test, anova.mlm GG/HF, paired t.test, p.adjust holm).

Skips cleanly when ``Rscript`` is absent (CI installs Debian's ``r-base-core``).
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from analysis.exp2 import analyze_study
from analysis.load import read_ratings_csv
from tests.paths import FIXTURE_CSV, needs_shared

pytestmark = [needs_shared, pytest.mark.skipif(shutil.which("Rscript") is None, reason="Rscript not installed")]

R_SCRIPT = r"""
args <- commandArgs(trailingOnly = TRUE)
d <- read.csv(args[1], stringsAsFactors = FALSE)
d$perceived_safety <- (d$anxious_relaxed + d$agitated_calm + (6 - d$quiescent_surprised)) / 3
conds <- c("a", "b", "c", "d")
om <- list(); pc <- list()
for (m in c("anxious_relaxed", "agitated_calm", "quiescent_surprised", "perceived_safety", "comfort")) {
  w <- reshape(d[, c("participant", "condition", m)], idvar = "participant", timevar = "condition",
               direction = "wide")
  Y <- as.matrix(w[, paste0(m, ".", conds)])
  Y <- Y[complete.cases(Y), , drop = FALSE]
  n <- nrow(Y)
  long <- data.frame(participant = factor(rep(seq_len(n), 4)), condition = factor(rep(conds, each = n)),
                     y = as.vector(Y))
  s <- summary(aov(y ~ condition + Error(participant / condition), data = long))
  tab <- s[["Error: participant:condition"]][[1]]
  fit <- lm(Y ~ 1)
  mt <- mauchly.test(fit, X = ~1)
  sph <- anova(fit, X = ~1, test = "Spherical")
  eps <- stats:::sphericity(SSD(fit), X = ~1)  # the epsilons anova.mlm prints (its heading is rounded)
  om[[m]] <- data.frame(measure = m, n = n, F = tab[1, "F value"], p = tab[1, "Pr(>F)"],
                        df1 = tab[1, "Df"], df2 = tab[2, "Df"], W = unname(mt$statistic), pW = mt$p.value,
                        gg = eps$GG.eps, hf = eps$HF.eps,
                        p_gg = sph[["G-G Pr"]][1], p_hf = sph[["H-F Pr"]][1])
  prs <- combn(4, 2)
  ps <- c(); Fs <- c(); nm <- c()
  for (j in seq_len(ncol(prs))) {
    tt <- t.test(Y[, prs[1, j]], Y[, prs[2, j]], paired = TRUE)
    ps <- c(ps, tt$p.value); Fs <- c(Fs, unname(tt$statistic)^2)
    nm <- c(nm, paste0(conds[prs[1, j]], "-", conds[prs[2, j]]))
  }
  pc[[m]] <- data.frame(measure = m, contrast = nm, F = Fs, p = ps, p_holm = p.adjust(ps, "holm"))
}
write.csv(do.call(rbind, om), args[2], row.names = FALSE)
write.csv(do.call(rbind, pc), args[3], row.names = FALSE)
"""


def test_fixture_matches_r(tmp_path: Path) -> None:
    script = tmp_path / "check.R"
    script.write_text(R_SCRIPT)
    om_csv, pc_csv = tmp_path / "om.csv", tmp_path / "pc.csv"
    subprocess.run(["Rscript", str(script), str(FIXTURE_CSV), str(om_csv), str(pc_csv)], check=True, timeout=60)
    r_om = pd.read_csv(om_csv).set_index("measure")
    r_pc = pd.read_csv(pc_csv)
    res = analyze_study(read_ratings_csv(FIXTURE_CSV))
    om = res["omnibus"].set_index("measure").loc[r_om.index]
    tol = {"rtol": 1e-6, "atol": 1e-12}
    assert list(om["n"]) == list(r_om["n"]) == [16, 16, 16, 16, 14]
    np.testing.assert_array_equal(om[["df1", "df2"]].to_numpy(), r_om[["df1", "df2"]].to_numpy())
    pairs = {
        "F": "F",
        "p": "p",
        "mauchly_W": "W",
        "mauchly_p": "pW",
        "eps_gg": "gg",
        "p_gg": "p_gg",
        "p_hf": "p_hf",
    }
    for ours, theirs in pairs.items():
        np.testing.assert_allclose(om[ours], r_om[theirs], **tol, err_msg=ours)
    # R reports the HF epsilon unclipped; the corrected p uses min(1, eps)
    np.testing.assert_allclose(om["eps_hf"], np.minimum(1.0, r_om["hf"]), **tol)
    t2 = res["table2"]
    assert list(zip(t2["measure"], t2["contrast"], strict=True)) == list(
        zip(r_pc["measure"], r_pc["contrast"], strict=True)
    )
    for col in ("F", "p", "p_holm"):
        np.testing.assert_allclose(t2[col], r_pc[col], **tol, err_msg=col)
