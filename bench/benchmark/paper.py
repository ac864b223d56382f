"""The paper's own figures, as data, for comparison beside ours (never as targets to fit).

Pickup et al., "An evaluation of canonical forms for non-rigid 3D shape
retrieval", Graphical Models 2018.  Every figure here is transcribed from the
paper's Tables 2, 4, 6 and 7 as summarised in the project's design notes
(methods.md, "The paper's own figures"), which give them as ranges over the
paper's data sets and machines; nothing is added that those notes do not
give.  The protocol's simplification sizes are the paper's (2,000 vertices for
the all-pairs MDS rows, 1,500 for Yusuf and Liu, 5,000 for Lian).
"""

from __future__ import annotations

__all__ = ["PAPER_SIMPLIFICATION", "TABLE7_SECONDS", "TABLE7_MESH_VERTICES", "RETRIEVAL_REFERENCE",
           "TABLE6_REFERENCE", "SOURCE", "retrieval_reference"]

SOURCE = "Pickup et al. 2018 (Graphical Models), as transcribed in methods.md 'The paper's own figures'"

#: vertices each row's input is simplified to under ``--protocol paper``
PAPER_SIMPLIFICATION = {
    "classic_mds": 2000,
    "fast_mds": 2000,
    "ls_mds": 2000,
    "nonmetric_mds": 2000,
    "accelerated_mds_10": 2000,
    "accelerated_mds_20": 2000,
    "yusuf": 1500,
    "liu": 1500,
    "lian": 5000,
}

#: Table 7, average seconds per model on the authors' machines, (low, high) over their data sets
TABLE7_SECONDS = {
    "classic_mds": (45.0, 45.0),
    "fast_mds": (44.0, 44.0),
    "nonmetric_mds": (92.0, 104.0),
    "ls_mds": (65.0, 65.0),
    "constrained_mds": (10.0, 99.0),
    "accelerated_mds_10": (0.6, 7.0),
    "accelerated_mds_20": (0.6, 7.0),
    "gps": (0.2, 1.0),
    "euclidean_random": (23.0, 600.0),
    "euclidean_normalised": (23.0, 600.0),
    "skeleton": (11.0, 94.0),
    "lian": (1200.0, 1200.0),  # "about 20 min"
    "yusuf": (23.0, 32.0),
    "liu": (480.0, 480.0),  # "about 8 min"
}

#: the paper's mesh sizes behind Table 7 (mean vertices of each data set)
TABLE7_MESH_VERTICES = {"Real humans": 15_000, "Synthetic humans": 60_000, "Non-rigid": 9_600}

#: Tables 2 and 4: (data set, framework) -> {row: {metric: value}}; only what methods.md gives
RETRIEVAL_REFERENCE = {
    ("TOSCA (Table 4, 80 models, 9 classes)", "cmbof"): {
        "original": {"nn": 0.74, "ft": 0.50, "st": 0.71, "dcg": 0.76},
        "constrained_mds": {"nn": 0.88, "ft": 0.71, "st": 0.89, "dcg": 0.89},
        "yusuf": {"nn": 0.88, "ft": 0.65},
    },
    ("TOSCA (Table 4, 80 models, 9 classes)", "3dsp"): {
        "original": {"nn": 0.54, "ft": 0.37, "st": 0.55, "dcg": 0.66},
        "constrained_mds": {"nn": 0.68, "ft": 0.53, "st": 0.78, "dcg": 0.77},
    },
    ("Synthetic humans (Table 2, pose shared across subjects)", "cmbof"): {
        "original": {"ft": 0.07},
        "best rows": {"ft": (0.20, 0.24)},
    },
}

#: Table 6: fraction of wrong nearest neighbours sharing the query's pose on the human sets
TABLE6_REFERENCE = {"most rows": (0.92, 1.00), "gps": (0.25, 0.83)}


def retrieval_reference(layout: str | None, name: str) -> list:
    """The paper's retrieval figures for the data set most like ours: ``[(title, framework, rows)]``.

    TOSCA folders get Table 4; the human sets (``synthetic_humans``, SHREC'14,
    FAUST) get Table 2's synthetic-humans figures.  The built-in ``synthetic``
    set is none of the paper's: every reference is listed, for scale only.
    """
    layout = (layout or "").lower()
    if layout == "tosca":
        keys = [k for k in RETRIEVAL_REFERENCE if k[0].startswith("TOSCA")]
    elif layout in ("synthetic_humans", "shrec14", "faust") or "humans" in name:
        keys = [k for k in RETRIEVAL_REFERENCE if k[0].startswith("Synthetic humans")]
    else:
        keys = list(RETRIEVAL_REFERENCE)
    return [(k[0], k[1], RETRIEVAL_REFERENCE[k]) for k in keys]
