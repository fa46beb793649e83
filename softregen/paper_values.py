"""The numbers Horibe et al. report, as facts to set beside ours.

Every value is copied from the paper's text or tables (Horibe, Walker, Berg Palm, Sudhakaran,
Risi, "Severe Damage Recovery in Evolving Soft Robots through Differentiable Programming",
arXiv:2206.06674) with where it is printed: table and section, and the line of the paper's
LaTeX source (the project holds the source, not the typeset PDF, so page numbers are not
recorded; a line locates a value exactly). Sections are numbered as the paper's source numbers
them: 3.1 2D robots, 3.2 3D robots, 4.1 evolutionary regeneration (4.1.1, 4.1.2), 4.2
differentiable regeneration (4.2.1 architecture and training, 4.2.2 similarity and
locomotion, 4.2.3 evolutionary vs differentiable).

Distances are in voxel lengths, fractions in [0, 1] (the paper prints percent); ``printed``
keeps the paper's own spelling of each value.
"""

from __future__ import annotations

from dataclasses import dataclass

TARGETS = ("Biped", "Tripod", "Multiped")  # the paper's three regeneration targets, in its order
CUTS = ("left", "right", "top", "bottom", "front", "back")


@dataclass(frozen=True)
class PaperValue:
    """One number of the paper."""

    topic: str          # "table1", "table2", "table3", "evolution-2d", ... (what it belongs to)
    target: str         # "Biped", "Tripod", "Multiped", or "" for a value of no one target
    quantity: str       # e.g. "similarity", "left damaged", "population"
    value: float | str | None  # the number (fractions for percentages); None: not given as a number
    printed: str        # the value as the paper prints it
    where: str          # table / section, and the line of the paper's LaTeX source


def _t1(target, network, matched, sim, orig, dam, dam_r, reg, reg_r, line):
    where = f"Table 1 (section 4.1.2), paper.tex l. {line}"
    rows = [("network", network, network),
            ("similarity", sim, f"{round(100 * sim)}% ({matched}/729)"),
            ("matched cells", matched, f"{matched}/729"),
            ("original distance", orig, f"{orig:g}"),
            ("damaged distance", dam, f"{dam:g}"),
            ("damaged", dam_r, f"{100 * dam_r:g}%"),
            ("regrown distance", reg, f"{reg:g}"),
            ("regrown", reg_r, f"{100 * reg_r:g}%")]
    return [PaperValue("table1", target, q, v, p, where) for q, v, p in rows]


def _t2(target, damaged, regrown, lines):
    out = []
    for which, values, line in (("damaged", damaged, lines[0]), ("regrown", regrown, lines[1])):
        for cut, v in zip(CUTS, values):
            out.append(PaperValue("table2", target, f"{cut} {which}", v / 100, f"{v:g}%",
                                  f"Table 2 (section 4.2.2), paper.tex l. {line}"))
    return out


def _t3(target, values, line):
    return [PaperValue("table3", target, cut, v / 100, f"{v:g}%", f"Table 3 (section 4.2.2), paper.tex l. {line}")
            for cut, v in zip(CUTS, values)]


VALUES: tuple[PaperValue, ...] = tuple(
    # --- Table 1: evolutionary regeneration after the left cut (section 4.1) ---------------------
    _t1("Biped", "feed forward", 718, 0.98, 40.4, 27.2, 0.67, 35.1, 0.86, 250)
    + _t1("Tripod", "feed forward", 728, 0.99, 44.5, 1.63, 0.036, 20.3, 0.45, 251)
    + _t1("Multiped", "recurrent", 667, 0.91, 42.7, 5.36, 0.12, 9.6, 0.22, 252)
    # --- Table 2: locomotion of damaged and regrown bodies, fraction of the original ------------
    + _t2("Biped", (67, 17, 9, 1, 23, 1), (98, 98, 100, 103, 94, 93), (383, 384))
    + _t2("Tripod", (5, 14, 22, 22, 16, 12), (100, 100, 100, 100, 100, 100), (386, 387))
    + _t2("Multiped", (12, 3, 10, 3, 15, 10), (98, 43, 25, 95, 83, 97), (389, 390))
    # --- Table 3: similarity of the regrown bodies (differentiable NCA) --------------------------
    + _t3("Biped", (99.4, 99.7, 100, 99.1, 99.4, 99.1), 405)
    + _t3("Tripod", (100, 100, 100, 100, 100, 100), 406)
    + _t3("Multiped", (99.7, 99.1, 97.9, 98.2, 97.9, 98.8), 407)
    + [
        # --- evolution of 2D robots (section 3.1) ----------------------------------------------
        PaperValue("evolution-2d", "", "population", 300, "300", "section 3.1, paper.tex l. 153"),
        PaperValue("evolution-2d", "", "generations", 500, "500", "section 3.1, paper.tex l. 153"),
        PaperValue("evolution-2d", "", "mutation sigma", 0.03, "0.03", "section 3, paper.tex l. 148"),
        PaperValue("evolution-2d", "", "runs per network", 10, "ten", "section 3.1, paper.tex l. 155"),
        PaperValue("evolution-2d", "", "hours per run", 12, "around 12 hours on 8 CPUs",
                   "section 3.1, paper.tex l. 153"),
        PaperValue("evolution-2d", "", "best fitness reached", None,
                   "not printed (Fig. 3b plots it; LSTM slightly above feed forward)",
                   "Fig. 3b, section 3.1, paper.tex l. 184"),
        PaperValue("evolution-2d", "", "feed forward minus LSTM, last generation", None,
                   "LSTM fitter, \"although only slightly\" (ten runs each; no test reported)",
                   "Fig. 3b, section 3.1, paper.tex l. 155, 184"),
        # --- evolution of 3D robots (section 3.2) ----------------------------------------------
        PaperValue("evolution-3d", "", "population", 100, "100", "section 3.2, paper.tex l. 191"),
        PaperValue("evolution-3d", "", "generations", 300, "300", "section 3.2, paper.tex l. 191"),
        PaperValue("evolution-3d", "", "truncation", 0.2, "top 20%", "section 3.2, paper.tex l. 191"),
        PaperValue("evolution-3d", "", "runs per network", 24, "24", "section 3.2, paper.tex l. 223"),
        PaperValue("evolution-3d", "", "hours per run", "80-90", "around 80--90 hours on 1 CPU",
                   "section 3.2, paper.tex l. 191"),
        PaperValue("evolution-3d", "", "best fitness reached", None,
                   "not printed (Fig. 4b plots it; feed forward above LSTM)",
                   "Fig. 4b, section 3.2, paper.tex l. 224"),
        PaperValue("evolution-3d", "", "feed forward minus LSTM, last generation", None,
                   "feed forward fitter (24 runs each; no test reported)",
                   "Fig. 4b, section 3.2, paper.tex l. 223-224"),
        # --- evolutionary regeneration (section 4.1) -------------------------------------------
        PaperValue("regen-evolve", "", "population", 1000, "1,000", "section 4.1.1, paper.tex l. 240"),
        PaperValue("regen-evolve", "", "generations", 1000, "1,000", "section 4.1.1, paper.tex l. 240"),
        PaperValue("regen-evolve", "", "growth steps", 10, "10", "section 4.1.1, paper.tex l. 240"),
        PaperValue("regen-evolve", "", "better network is the locomotion network's", "all three",
                   "all three (biped = feed forward, tripod = feed forward, multiped = recurrent)",
                   "section 4.1.2, paper.tex l. 260"),
        PaperValue("regen-evolve", "Biped", "hours", 45, "45 hours, one CPU core (2.7 GHz Xeon E5)",
                   "section 4.1.2, paper.tex l. 261"),
        PaperValue("regen-evolve", "Tripod", "hours", 23, "23 hours, one CPU core (2.7 GHz Xeon E5)",
                   "section 4.1.2, paper.tex l. 261"),
        PaperValue("regen-evolve", "Multiped", "hours", 100, "100 hours, one CPU core (2.7 GHz Xeon E5)",
                   "section 4.1.2, paper.tex l. 261"),
        # --- differentiable regeneration (section 4.2) -----------------------------------------
        PaperValue("train-regen", "", "step budget", 20000, "20,000 steps unless the loss reaches 0",
                   "section 4.2.2, paper.tex l. 354"),
        PaperValue("train-regen", "Biped", "training steps", 8903, "8903", "section 4.2.2, paper.tex l. 354"),
        PaperValue("train-regen", "Tripod", "training steps", 8066, "8066", "section 4.2.2, paper.tex l. 354"),
        PaperValue("train-regen", "Multiped", "training steps", 20000, "20000", "section 4.2.2, paper.tex l. 354"),
        PaperValue("train-regen", "Biped", "training minutes", 15, "15 minutes (GeForce GTX 1650)",
                   "section 4.2.2, paper.tex l. 354"),
        PaperValue("train-regen", "Tripod", "training minutes", 12, "12 minutes (GeForce GTX 1650)",
                   "section 4.2.2, paper.tex l. 354"),
        PaperValue("train-regen", "Multiped", "training minutes", 48, "48 minutes (GeForce GTX 1650)",
                   "section 4.2.2, paper.tex l. 354"),
        PaperValue("regrow", "", "growth steps", 60, "60", "section 4.2.2, paper.tex l. 362"),
        PaperValue("regrow", "", "growth similarity", 1.0, "all grown morphologies completely matched",
                   "section 4.2.2, Fig. 7, paper.tex l. 362"),
        PaperValue("regrow", "Biped", "regrowth steps", 200, "200", "section 4.2.2, paper.tex l. 398"),
        PaperValue("regrow", "Tripod", "regrowth steps", 150, "150", "section 4.2.2, paper.tex l. 398"),
        PaperValue("regrow", "Multiped", "regrowth steps", 200, "200", "section 4.2.2, paper.tex l. 398"),
        PaperValue("regrow", "", "lowest similarity after a cut", 0.95, "more than 95% for all three",
                   "section 4.2.3, paper.tex l. 420"),
        PaperValue("regrow", "", "regrown locomotion", 0.8,
                   "more than 80% after all damage, except Right and Top of the Multiped",
                   "abstract, section 5, paper.tex l. 44, 435"),
        PaperValue("regrow", "", "Fig. 9: differentiable-regrown travels further than evolution-regrown", "all three",
                   "for all three soft robots", "section 4.2.3, Fig. 9, paper.tex l. 422"),
        # --- damage beyond the paper's seven (issue 28): the paper claims, and does not measure ---
        PaperValue("damage-sweep", "", "severe damage", None,
                   "\"able to recover from extreme forms of damage\"; \"capable of regenerating from severe "
                   "damage\" (tested on six cuts of 3 of 7 columns and a radius-3 sphere)",
                   "Fig. 1 caption, section 4.2.1, paper.tex l. 62, 328"),
    ])

_INDEX = {(v.topic, v.target, v.quantity): v for v in VALUES}
assert len(_INDEX) == len(VALUES), "duplicate paper value"


def get(topic: str, target: str, quantity: str) -> PaperValue:
    """The paper's value of one quantity (KeyError, naming it, if the paper gives none)."""
    try:
        return _INDEX[(topic, target, quantity)]
    except KeyError:
        raise KeyError(f"the paper reports no {quantity!r} for {target or 'the experiment'} in {topic}") from None


def value(topic: str, target: str | None, quantity: str, default=None):
    """The number of ``get``, or ``default`` when ``target`` is None or the paper gives none."""
    if target is None or (topic, target, quantity) not in _INDEX:
        return default
    return _INDEX[(topic, target, quantity)].value


def table():
    """Every value as a pandas DataFrame (one row each)."""
    import pandas as pd

    return pd.DataFrame([v.__dict__ for v in VALUES])
