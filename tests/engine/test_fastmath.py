"""The vectorisable float32 math (engine/fastmath.py) against numpy and libm."""

import numba
import numpy as np

from relief.engine.fastmath import exp2, log2, power


@numba.njit
def _logs_and_exps(x, y, logs, exps):
    for i in range(x.shape[0]):
        logs[i] = log2(x[i])
    for i in range(y.shape[0]):
        exps[i] = exp2(y[i])


def test_log2_and_exp2_agree_with_numpy_to_a_few_ulps():
    rng = np.random.default_rng(2)
    x = np.concatenate([np.exp(rng.uniform(np.log(1e-37), np.log(1e37), 100_000)), [1.0, 2.0, 0.5, 3.0]]).astype(np.float32)
    y = np.concatenate([rng.uniform(-125.9, 126.9, 100_000), [0.0, 1.0, -1.0, 10.0, -200.0, 300.0]]).astype(np.float32)
    logs, exps = np.empty_like(x), np.empty_like(y)
    _logs_and_exps(x, y, logs, exps)
    want = np.log2(x.astype(np.float64))
    assert np.abs(logs - want).max() <= 4 * np.spacing(np.maximum(np.abs(want), 1.0).astype(np.float32)).max()
    assert logs[-4:-1].tolist() == [0.0, 1.0, -1.0] and abs(logs[-1] - np.log2(3.0)) < 3e-7  # powers of 2 exactly
    clamped = np.clip(y.astype(np.float64), -126, 127)
    np.testing.assert_allclose(exps, np.exp2(clamped), rtol=4e-7)
    assert exps[-6:-2].tolist() == [1.0, 2.0, 0.5, 1024.0]  # whole powers exactly
    assert exps[-2] == np.float32(2.0 ** -126) and exps[-1] == np.float32(2.0 ** 127)  # clamped, not inf or 0


@numba.njit
def _powers(x, n, out, libm):
    for i in range(x.shape[0]):
        out[i] = power(x[i], n[i])
        libm[i] = np.exp2(n[i] * np.log2(x[i])) if x[i] > np.float32(0.0) else np.float32(0.0)


def test_the_vectorisable_power_agrees_with_libm():
    # the specular power x ** n, x = N·H in [0, 1] (a rounding past 1 too), n the shininess (0,
    # 10000], against what the shading computed before: libm's exp2(n log2 x) in float32
    rng = np.random.default_rng(5)
    x = np.concatenate([rng.uniform(0, 1, 200_000) ** rng.uniform(0.01, 4, 200_000),
                        [0.0, 1.0, 1.0000001, 1e-30, 1e-45, 0.5, 0.9999999]]).astype(np.float32)
    n = np.concatenate([np.exp(rng.uniform(np.log(1e-3), np.log(1e4), 200_000)),
                        [16.0, 16.0, 200.0, 2.0, 2.0, 3.0, 10000.0]]).astype(np.float32)
    got, libm = np.empty_like(x), np.empty_like(x)
    _powers(x, n, got, libm)
    seen = libm > 1e-6  # 255 ks x ** n above a millionth of a colour level
    assert seen.sum() > 100_000
    np.testing.assert_allclose(got[seen], libm[seen], rtol=3e-6)
    normal = libm > 2.0 ** -120
    np.testing.assert_allclose(got[normal], libm[normal], rtol=3e-5)  # float32's exponent rounding at |n log2 x| ~ 100
    assert (np.abs(got[~normal]) < 2.0 ** -118).all()  # underflow: 0, or about the smallest float
    assert got[x == 0].tolist() == [0.0] and got[x == 1].tolist() == [1.0]
    exact = np.power(x.astype(np.float64), n.astype(np.float64))  # no worse than libm's formula
    assert np.abs(got - exact)[seen].max() <= 1.5 * np.abs(libm - exact)[seen].max()
    # what the pictures see: 255 x ** n rounded to a colour level, as libm's gives it
    flips = np.rint(np.float32(255) * got) != np.rint(np.float32(255) * libm)
    assert flips.mean() < 1e-4
