import numpy as np
import pytest
from hypothesis import settings

import kneelab

settings.register_profile("ci", max_examples=60, deadline=None)
settings.load_profile("ci")


@pytest.fixture(scope="session")
def leg():
    return kneelab.TwoLinkLeg(kneelab.LegParams.paper(), gravity="up")


def ref_at(reference, t):
    return reference(t)


def lyapunov_bc(result, gains):
    """V = 1/2|e1|^2 + 1/2|e2|^2 along a Result, e2 = (qd - qd_ref) + K1 e1."""
    K1 = np.array([gains[0], gains[2]])
    e1 = result.q - result.q_ref
    e2 = result.qd - result.qd_ref + K1 * e1
    return 0.5 * np.sum(e1 * e1 + e2 * e2, axis=1)
