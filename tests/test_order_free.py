"""Vocabularies independent of the order of the input meshes (CM-BOF; 3DSP in test_spatial_pyramid)."""

from __future__ import annotations

import numpy as np
import pytest

from canonforms.retrieval import CMBOF
from conftest import BACKENDS
from meshes import bumpy


@pytest.mark.parametrize("codebook", ["random", "kmeans"])
def test_cmbof_shuffled_inputs_permute_the_distance_matrix(codebook):
    shapes = [bumpy(s, sub=2) for s in range(4)]
    kw = dict(resolution=64, n_words=16, pose="pca", codebook=codebook, progress=False, device=BACKENDS[0])
    D = CMBOF(**kw).distance_matrix(shapes)
    perm = np.array([2, 0, 3, 1])
    D2 = CMBOF(**kw).distance_matrix([shapes[i] for i in perm])
    np.testing.assert_allclose(D2, D[np.ix_(perm, perm)], rtol=0, atol=1e-6)


def test_cmbof_n_codebooks():
    shapes = [bumpy(s, sub=2) for s in range(3)]
    kw = dict(resolution=64, n_words=16, pose="pca", progress=False, device=BACKENDS[0])
    D = CMBOF(**kw).distance_matrix(shapes)
    cm = CMBOF(n_codebooks=3, **kw)
    D3 = cm.distance_matrix(shapes)
    assert cm.distance_matrices_.shape == (3, 3, 3) and len(cm.codebooks_) == 3
    np.testing.assert_allclose(D3, D, atol=1e-6)  # the first codebook is the default one
    assert not np.array_equal(cm.codebooks_[1].words, cm.codebooks_[0].words)
    with pytest.raises(ValueError, match="n_codebooks"):
        CMBOF(n_codebooks=0)
