"""The information of the identification along a motion and the accuracy it predicts
(docs/method.md §8).

Symbols (SI units; W the base frame, z up, gravity in W; B the body frame = the sensor's
frame, its origin A; the unknowns those ``fayet_identify`` estimates by default):

- unknowns ``x`` (17,): ``vech(H)`` (10, :mod:`fayet_ros.core.layout`), the sensor offset
  ``(b_F, b_M)`` (6, in B axes), the wrench's clock offset ``d`` [s] (docs/method.md §3.15)
- per sample: ``Psi = [[ω×ω× + α×, u], [0, 0]]``, ``u = R^T (T̈ - gravity)`` (M9) and its
  time derivative ``dPsi = [[α×ω× + ω×α× + α̇×, u̇], [0, 0]]``, ``u̇ = R^T T⃛ - ω × u``
  (ω, α, α̇ in B axes, :mod:`fayet_ros.excite.motion`)
- regressor ``G`` (6, 17): the torque and force rows of the model wrench
  ``Psi Z - Z Psi^T + K`` (M11), (M33) for each unknown, and ``-dGamma`` for d, with
  ``dGamma = dPsi H0 - H0 dPsi^T`` the derivative of the true wrench at the payload guess H0
  (the model of the recorded wrench is ``Gamma - d dGamma`` to first order, (M52))
- white wrench noise of σ_F [N], σ_M [N m] per axis at ``rate`` f_w: its spectral density
  σ²/f_w; least squares on the filtered samples (the same filter on both sides, §5.3,
  its pass band above the motion's content) then has the information

      Info = f_w ∫ G^T diag(σ_M^-2 (3), σ_F^-2 (3)) G dt
           = f_w / σ_M² [[N_s, -b_d], [-b_d^T, 2 a_s]]

  with ``N_s``, ``b_d``, ``a_s`` the force-weighted (s = σ_M / σ_F, §3.7) normal matrix, lag
  vector and lag curvature of the estimator's own running sums (:class:`FayetSums` fed the
  noise-free model wrench): :func:`information` computes it that way, :class:`Regressor`
  the first way (the optimiser's, with its gradient); a test checks they agree
- predicted covariance ``C = Info^-1``; of (m, c, I_G) by the delta method at H0
  (:func:`fayet_ros.core.uncertainty.derived_jacobian`)
- criteria (minimised): ``inertia``: ``log E ||ΔI_G||_F^2 = log tr(J_I C J_I^T W_F)``
  (W_F weighs the off-diagonal entries twice); ``d-optimal``: ``-log det Info``

Numpy only; no ROS.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fayet_ros.core.inertia import InertialParameters, box
from fayet_ros.core.layout import WITH_BIAS
from fayet_ros.core.sums import FayetSums, rhs_of
from fayet_ros.core.uncertainty import derived_jacobian, weighted_normal_equations
from fayet_ros.excite.motion import BodyMotion, body_motion
from fayet_ros.robot.model import Chain

__all__ = [
    'GRAVITY',
    'CRITERIA',
    'DesignError',
    'WrenchNoise',
    'Prediction',
    'payload_guess',
    'psi_of',
    'Regressor',
    'information',
    'predict',
]


GRAVITY = (0.0, 0.0, -9.81)


CRITERIA = ('inertia', 'd-optimal')


#: Unknowns: 16 of the layout with the offset, then the clock offset
N_UNKNOWNS = WITH_BIAS.n + 1


# Frobenius weights of the upper triangle of I_G (xx, xy, xz, yy, yz, zz)
_FROBENIUS = np.array([1.0, 2.0, 2.0, 1.0, 2.0, 1.0])


#: Samples of a motion: q, qd, qdd, qddd (n, k each)
Sequence4 = tuple[
    NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]
]


class DesignError(Exception):
    """A motion that cannot be designed as asked (limits that leave no room, a start outside
    them)."""


@dataclass(frozen=True)
class WrenchNoise:
    """White noise of the wrench per axis: ``force`` σ [N], ``torque`` σ [N m], sampled at
    ``rate`` [Hz]."""

    force: float = 0.2
    torque: float = 0.01
    rate: float = 1000.0

    def __post_init__(self) -> None:
        if not (self.force > 0 and self.torque > 0 and self.rate > 0):
            raise DesignError(
                f'expected noise > 0 and a rate > 0, got {self.force} N, {self.torque} N m, '
                f'{self.rate} Hz'
            )

    @property
    def weights(self) -> NDArray[np.float64]:
        """``f_w diag(σ_M^-2 (3), σ_F^-2 (3))`` of the regressor's rows (torque, force)."""
        return self.rate * np.array([self.torque**-2] * 3 + [self.force**-2] * 3)


def payload_guess(mass: float, com: ArrayLike) -> InertialParameters:
    """A guess of the payload from its mass and COM: a uniform cube of 0.1 m at the COM."""
    if not mass > 0:
        raise DesignError(f'expected a payload mass > 0, got {mass}')
    return box(float(mass), [0.1, 0.1, 0.1], center=np.asarray(com, dtype=np.float64))


def _hat(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """``v×`` (n, 3, 3) of rows (n, 3)."""
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def psi_of(
    m: BodyMotion, gravity: ArrayLike = GRAVITY
) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
    """``Psi`` and (with the jerks in ``m``) ``dPsi`` (n, 4, 4) of the module docstring."""
    g = np.asarray(gravity, dtype=np.float64)
    n = m.T.shape[0]
    W, Al = _hat(m.omega), _hat(m.alpha)
    Psi = np.zeros((n, 4, 4))
    Psi[:, :3, :3] = W @ W + Al  # R^T R̈
    u = np.einsum('nji,nj->ni', m.R, m.acceleration - g)  # R^T (T̈ - gravity)
    Psi[:, :3, 3] = u
    if m.jerk is None or m.alpha_dot is None:
        return Psi, None
    dPsi = np.zeros((n, 4, 4))
    dPsi[:, :3, :3] = Al @ W + W @ Al + _hat(m.alpha_dot)
    dPsi[:, :3, 3] = np.einsum('nji,nj->ni', m.R, m.jerk) - np.cross(m.omega, u)
    return Psi, dPsi


def _psi_to_rows() -> NDArray[np.float64]:
    """``T`` (16, 60): ``vec(Psi) T`` = the torque and force rows (6) of ``Psi E_a - E_a
    Psi^T`` for the ten symmetric basis matrices E_a (a = 0..9), row-major (6, 10)."""
    E = WITH_BIAS.basis[:10]
    out = np.zeros((16, 6, 10))
    for idx in range(16):
        P = np.zeros((4, 4))
        P.flat[idx] = 1.0
        A = P @ E - E @ P.T  # (10, 4, 4)
        out[idx, 0], out[idx, 1], out[idx, 2] = A[:, 2, 1], A[:, 0, 2], A[:, 1, 0]
        out[idx, 3:] = A[:, :3, 3].T
    return out.reshape(16, 60)


PSI_ROWS = _psi_to_rows()


class Regressor:
    """The regressor G (n, 6, 17) of the module docstring along a chain, for a payload guess
    ``body``."""

    def __init__(
        self, chain: Chain, body: InertialParameters, gravity: ArrayLike = GRAVITY
    ) -> None:
        self.chain = chain
        self.body = body
        self.gravity = np.asarray(gravity, dtype=np.float64)
        self.h0 = WITH_BIAS.pack(body.pseudo_inertia)[:10]

    def of_psi(self, Psi: NDArray[np.float64], dPsi: NDArray[np.float64]) -> NDArray[np.float64]:
        n = Psi.shape[0]
        G = np.zeros((n, 6, N_UNKNOWNS))
        G[:, :, :10] = (Psi.reshape(n, 16) @ PSI_ROWS).reshape(n, 6, 10)
        G[:, 3:6, 10:13] = np.eye(3)  # b_F
        G[:, 0:3, 13:16] = np.eye(3)  # b_M
        G[:, :, 16] = -((dPsi.reshape(n, 16) @ PSI_ROWS).reshape(n, 6, 10) @ self.h0)
        return G

    def __call__(
        self,
        q: NDArray[np.float64],
        qd: NDArray[np.float64],
        qdd: NDArray[np.float64],
        qddd: NDArray[np.float64],
    ) -> NDArray[np.float64]:
        Psi, dPsi = psi_of(body_motion(self.chain, q, qd, qdd, qddd), self.gravity)
        assert dPsi is not None  # the jerks were given
        return self.of_psi(Psi, dPsi)


def information(
    chain: Chain,
    samples: Sequence4,
    weights: NDArray[np.float64],
    body: InertialParameters,
    noise: WrenchNoise,
    gravity: ArrayLike = GRAVITY,
) -> NDArray[np.float64]:
    """``Info`` (17, 17) of the module docstring from the estimator's running sums: the
    samples ``(q, qd, qdd, qddd)`` (n, k each) with integration ``weights`` (n,) [s], the
    model wrench of ``body`` (its offset zero) in place of the measured one."""
    Psi, dPsi = psi_of(body_motion(chain, *samples), gravity)
    assert dPsi is not None
    H0 = body.pseudo_inertia
    sums = FayetSums()
    Gamma = Psi @ H0 - H0 @ np.swapaxes(Psi, 1, 2)  # the model wrench, (M11)
    dGamma = dPsi @ H0 - H0 @ np.swapaxes(dPsi, 1, 2)
    sums.add(Psi, Gamma, weights, dGamma)
    s = noise.torque / noise.force  # the force weight of least variance (M25)
    N = weighted_normal_equations(sums, s, WITH_BIAS)[0]
    b_d = rhs_of(sums.Xd[None], sums.Gd[None], WITH_BIAS, s)[0]
    a_s = sums.a_torque + s * s * sums.a_force
    info = np.zeros((N_UNKNOWNS, N_UNKNOWNS))
    info[:16, :16], info[:16, 16], info[16, :16], info[16, 16] = N, -b_d, -b_d, 2 * a_s
    return noise.rate / noise.torque**2 * info


@dataclass(frozen=True)
class Prediction:
    """Predicted standard deviations: ``mass`` [kg], ``com`` (3,) [m], ``inertia`` (3, 3)
    [kg m²] of each entry of I_G, ``bias_force`` (3,) [N], ``bias_torque`` (3,) [N m],
    ``time_offset`` [s]; ``com_rms`` = sqrt E|Δc|², ``inertia_rms`` = sqrt E||ΔI_G||_F²,
    ``inertia_relative`` = ``inertia_rms`` / ||I_G||_F of the guess. Infinite where the
    motion leaves a direction unexcited."""

    mass: float
    com: NDArray[np.float64]
    inertia: NDArray[np.float64]
    bias_force: NDArray[np.float64]
    bias_torque: NDArray[np.float64]
    time_offset: float
    com_rms: float
    inertia_rms: float
    inertia_relative: float


def _covariance(info: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """Info^-1 by a Cholesky factor of the unit-diagonal Info; None when it is singular."""
    d = np.sqrt(np.maximum(np.diag(info), 1e-300))
    S = info / np.outer(d, d)
    w = np.linalg.eigvalsh(S)
    if not w[0] > 1e-12 * w[-1]:
        return None
    return np.linalg.inv(S) / np.outer(d, d)


def predict(info: NDArray[np.float64], body: InertialParameters) -> Prediction:
    """The standard deviations (:class:`Prediction`) of the information ``info`` (17, 17) at
    the payload guess ``body``."""
    C = _covariance(info)
    if C is None:
        inf3 = np.full(3, np.inf)
        return Prediction(np.inf, inf3, np.full((3, 3), np.inf), inf3, inf3, np.inf,
                          np.inf, np.inf, np.inf)  # fmt: skip
    x0 = np.concatenate([WITH_BIAS.pack(body.pseudo_inertia), [0.0]])
    J = derived_jacobian(x0)  # (10, 17)
    D = J @ C @ J.T
    var = np.maximum(np.diag(D), 0.0)
    std_I = np.zeros((3, 3))
    std_I[np.triu_indices(3)] = np.sqrt(var[4:])
    std_I = std_I + np.triu(std_I, 1).T
    inertia_rms = float(np.sqrt(_FROBENIUS @ var[4:]))
    bias = np.sqrt(np.maximum(np.diag(C)[10:16], 0.0))
    return Prediction(
        mass=float(np.sqrt(var[0])),
        com=np.sqrt(var[1:4]),
        inertia=std_I,
        bias_force=bias[:3],
        bias_torque=bias[3:],
        time_offset=float(np.sqrt(max(C[16, 16], 0.0))),
        com_rms=float(np.sqrt(var[1:4].sum())),
        inertia_rms=inertia_rms,
        inertia_relative=inertia_rms / float(np.linalg.norm(body.inertia)),
    )


# ------------------------------------------------------------------------------- criteria
def criterion_of(
    name: str, body: InertialParameters
) -> Callable[[NDArray[np.float64]], tuple[float, NDArray[np.float64]]]:
    """``f(Info) -> (value, df/dInfo)`` of a criterion (module docstring)."""
    if name not in CRITERIA:
        raise DesignError(f'expected a criterion in {", ".join(CRITERIA)}, got {name!r}')
    x0 = np.concatenate([WITH_BIAS.pack(body.pseudo_inertia), [0.0]])
    J_I = derived_jacobian(x0)[4:]  # (6, 17): the upper triangle of I_G
    Wj = J_I.T @ (_FROBENIUS[:, None] * J_I)  # (17, 17)

    def inertia(info: NDArray[np.float64]) -> tuple[float, NDArray[np.float64]]:
        C = _covariance(info)
        if C is None:
            return np.inf, np.zeros_like(info)
        t = float(np.sum(Wj * C))  # tr(Wj C)
        # d log tr(Wj Info^-1) = -Info^-1 Wj Info^-1 / tr
        return float(np.log(t)), -(C @ Wj @ C) / t

    def d_optimal(info: NDArray[np.float64]) -> tuple[float, NDArray[np.float64]]:
        C = _covariance(info)
        if C is None:
            return np.inf, np.zeros_like(info)
        sign, logdet = np.linalg.slogdet(info)
        return -float(logdet), -C

    return inertia if name == 'inertia' else d_optimal
