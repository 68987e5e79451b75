"""Row-wise products: the known answers of ``@``, summed in a fixed order, each row alone in its batch."""

import numpy as np
import pytest

from dkmpc.plant.rowwise import (
    RowwiseMatrix,
    cross_rows,
    dot_rows,
    matmul_rows,
    matvec_rows,
    norm_rows,
    vecmat_rows,
)


def test_rowwise_matrix_is_the_matrix_product():
    rng = np.random.default_rng(0)
    c = rng.normal(size=(7, 5))
    c[2] = 0.0  # a row of zeros and a column with one term
    c[:, 3] = 0.0
    c[4, 3] = 2.5
    x = rng.normal(size=(9, 7))
    m = RowwiseMatrix(c)
    assert m.shape == (7, 5) and m.rows.shape == (5, 6)
    np.testing.assert_allclose(m(x), x @ c, rtol=0, atol=1e-13)
    # integers: exact
    xi, ci = rng.integers(-9, 9, size=(4, 7)).astype(float), rng.integers(-9, 9, size=(7, 5)).astype(float)
    np.testing.assert_array_equal(RowwiseMatrix(ci)(xi), xi @ ci)
    assert m(x).shape == (9, 5) and RowwiseMatrix(np.zeros((3, 2)))(np.ones((2, 3))).tolist() == [[0, 0], [0, 0]]


def test_terms_are_summed_in_the_order_of_k():
    # in order ((1e16 + 1) - 1e16) + 1 is 1: the first 1 is lost against 1e16, the last is kept
    x = np.array([[1e16, 1.0, -1e16, 1.0]])
    assert RowwiseMatrix(np.ones((4, 1)))(x)[0, 0] == 1.0
    assert dot_rows(x, np.ones((1, 4)))[0] == 1.0
    assert matvec_rows(np.ones((1, 1, 4)), x)[0, 0] == 1.0
    assert vecmat_rows(x, np.ones((1, 4, 1)))[0, 0] == 1.0
    assert matmul_rows(x[:, None, :], np.ones((1, 4, 1)))[0, 0, 0] == 1.0
    # negative controls: the same terms in other orders keep both 1s or lose both
    assert RowwiseMatrix(np.ones((4, 1)))(x[:, [0, 2, 1, 3]])[0, 0] == 2.0
    assert RowwiseMatrix(np.ones((4, 1)))(x[:, [0, 1, 3, 2]])[0, 0] == 0.0


@pytest.mark.parametrize("b", [1, 2, 3, 5, 17, 64])
def test_a_row_is_the_same_bits_alone_and_in_any_batch(b):
    rng = np.random.default_rng(b)
    c = RowwiseMatrix(rng.normal(size=(20, 6)))
    x = rng.normal(size=(b, 20))
    m3, a3, b3 = rng.normal(size=(b, 3, 3)), rng.normal(size=(b, 3)), rng.normal(size=(b, 3, 3))
    full = (c(x), dot_rows(a3, a3), norm_rows(x), matvec_rows(m3, a3), vecmat_rows(a3, m3), matmul_rows(m3, b3))
    for i in range(b):
        one = (
            c(x[i : i + 1]),
            dot_rows(a3[i : i + 1], a3[i : i + 1]),
            norm_rows(x[i : i + 1]),
            matvec_rows(m3[i : i + 1], a3[i : i + 1]),
            vecmat_rows(a3[i : i + 1], m3[i : i + 1]),
            matmul_rows(m3[i : i + 1], b3[i : i + 1]),
        )
        for f, o in zip(full, one):
            np.testing.assert_array_equal(f[i : i + 1], o)
    np.testing.assert_allclose(full[3], np.einsum("bij,bj->bi", m3, a3), rtol=0, atol=1e-13)
    np.testing.assert_allclose(full[4], np.einsum("bj,bji->bi", a3, m3), rtol=0, atol=1e-13)
    np.testing.assert_allclose(full[5], m3 @ b3, rtol=0, atol=1e-13)
    np.testing.assert_allclose(full[2], np.linalg.norm(x, axis=1), rtol=1e-15)


def test_cross_rows_and_bad_shapes():
    e = np.eye(3)
    np.testing.assert_array_equal(cross_rows(e[[0, 1]], e[[1, 2]]), e[[2, 0]])
    with pytest.raises(ValueError, match="expected"):
        RowwiseMatrix(np.ones((3, 2)))(np.ones((2, 4)))
    with pytest.raises(ValueError, match="finite"):
        RowwiseMatrix(np.array([[np.nan]]))
