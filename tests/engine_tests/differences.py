"""Central differences of observation equations by the engine's corrections (the Jacobians'
independent check)."""


def predicted_derivative(residual, state, level, c, h, of="photo"):
    """d(predicted)/d(correction c) by central differences of ``residual(state)`` (observed -
    predicted, so the sign is turned): of a photo (c 0..2: centre east, north, up along the
    level axes ``level`` at each centre; 3..5: omega, phi, kappa) or of a point (``of`` "point",
    c 0..2 along the level axes ``level`` at each point) or of the global unknown c (``of``
    "theta", state.theta), step ``h`` (m, rad, or the parameter's unit)."""
    values = []
    for sign in (1.0, -1.0):
        st = state.copy()
        if of == "theta":
            st.theta[c] += sign * h
        elif of == "point":
            st.points = st.points + sign * h * level[:, c, :]
        elif c < 3:
            st.centres = st.centres + sign * h * level[:, c, :]
        else:
            st.angles = st.angles.copy()
            st.angles[:, c - 3] += sign * h
        values.append(residual(st))
    return -(values[0] - values[1]) / (2 * h)
