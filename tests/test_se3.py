"""Property tests of the SE(3) helpers against plain numpy/scipy-free references."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from pydrake.math import RigidTransform, RotationMatrix

from teleop_drake import se3

finite = st.floats(-1.0, 1.0, allow_nan=False)
vectors = st.tuples(finite, finite, finite).map(np.array)
rotation_vectors = st.tuples(finite, finite, finite).map(lambda v: 3.0 * np.array(v))


def pose(w, p) -> RigidTransform:
    return RigidTransform(se3.rotation_exp(w), p)


def rodrigues(w) -> np.ndarray:
    """Independent reference: Rodrigues' formula in float64 numpy."""
    theta = np.linalg.norm(w)
    if theta < 1e-12:
        return np.eye(3)
    k = w / theta
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(theta) * K + (1 - np.cos(theta)) * K @ K


@given(rotation_vectors)
def test_exp_matches_rodrigues_and_log_inverts_it(w):
    R = se3.rotation_exp(w)
    np.testing.assert_allclose(R.matrix(), rodrigues(w), atol=1e-12)
    np.testing.assert_allclose(se3.rotation_exp(se3.rotation_log(R)).matrix(), R.matrix(), atol=1e-9)
    assert np.linalg.norm(se3.rotation_log(R)) <= np.pi + 1e-9


@given(rotation_vectors, vectors, rotation_vectors, vectors, st.floats(0.0, 1.0))
def test_interpolate_stays_on_the_geodesic(w1, p1, w2, p2, alpha):
    X1, X2 = pose(w1, p1), pose(w2, p2)
    X = se3.interpolate(X1, X2, alpha)
    R = X.rotation().matrix()
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)  # still a rotation
    total = se3.angle_between(X1.rotation(), X2.rotation())
    if total < np.pi - 1e-3:  # the geodesic is unique away from half turns
        assert np.isclose(se3.angle_between(X1.rotation(), X.rotation()), alpha * total, atol=1e-7)
        assert np.isclose(
            se3.angle_between(X.rotation(), X2.rotation()), (1 - alpha) * total, atol=1e-7
        )
    np.testing.assert_allclose(X.translation(), p1 + alpha * (p2 - p1), atol=1e-12)


@given(rotation_vectors, vectors, rotation_vectors, vectors,
       st.floats(1e-4, 0.5), st.floats(1e-4, 1.0))
def test_step_toward_respects_its_bounds_and_arrives(w1, p1, w2, p2, max_d, max_a):
    X1, X2 = pose(w1, p1), pose(w2, p2)
    X = se3.step_toward(X1, X2, max_d, max_a)
    assert np.linalg.norm(X.translation() - p1) <= max_d + 1e-12
    assert se3.angle_between(X1.rotation(), X.rotation()) <= max_a + 1e-9
    X_far = se3.step_toward(X1, X2, 10.0, 10.0)
    assert se3.pose_distance(X_far, X2) < 1e-6


@settings(max_examples=50)
@given(rotation_vectors, vectors, rotation_vectors, vectors)
def test_pose_distance_is_a_symmetric_formula(w1, p1, w2, p2):
    X, Y = pose(w1, p1), pose(w2, p2)
    d = se3.pose_distance(X, Y)
    assert np.isclose(d, se3.pose_distance(Y, X))
    assert se3.pose_distance(X, X) < 1e-7
    RX, RY = rodrigues(w1), rodrigues(w2)
    rotation_term = max(0.0, 1 - np.trace(RY.T @ RX) / 3)  # rounding can dip below 0
    reference = np.sqrt(np.sum((p1 - p2) ** 2) + 2 * 0.15**2 * rotation_term)
    assert np.isclose(d, reference, atol=1e-7)


def test_pose_vector_round_trip():
    X = RigidTransform(RotationMatrix.MakeXRotation(0.3) @ RotationMatrix.MakeZRotation(-2), [1, 2, 3])
    assert X.IsNearlyEqualTo(se3.vector_to_pose(se3.pose_to_vector(X)), 1e-12)
