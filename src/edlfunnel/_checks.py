"""Input validation and random-number helpers shared by every public function.

Every public entry point of edlfunnel validates its arguments here, so that bad input
fails early with a message that names the argument, instead of producing NaN funnels
deep inside a solver.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "as_generator",
    "seed_record",
    "random_start",
    "as_finite_array",
    "as_symmetric_matrix",
    "as_positive_definite",
    "as_positive_definite_stack",
    "read_only",
    "frozen_array",
    "PSD_RTOL",
]

#: A weight matrix counts as positive semidefinite when its smallest eigenvalue is above
#: −PSD_RTOL times its scale. Round-off of a semidefinite matrix built in floating point
#: leaves eigenvalues a few ε times its norm below zero (measured: rank-deficient B Bᵀ of
#: sizes 6 to 1000 reach −6e-16 relative), so 1e-12 accepts those with a factor 1000 to
#: spare and still refuses any eigenvalue that is negative by more than round-off.
PSD_RTOL = 1e-12


def as_generator(seed):
    """Return a :class:`numpy.random.Generator` for ``seed``.

    Parameters
    ----------
    seed : int, numpy.random.Generator, dict or None
        An integer seed, an existing generator (returned unchanged), a record made by
        :func:`seed_record` (the generator is rebuilt in the recorded state), or ``None``
        (fresh OS entropy; the run can still be repeated from the ``seed`` its result
        records).

    Returns
    -------
    numpy.random.Generator

    Raises
    ------
    TypeError
        For any other type.

    Examples
    --------
    >>> bool(as_generator(3).integers(10) == as_generator(3).integers(10))
    True
    """
    if isinstance(seed, np.random.Generator):
        return seed
    if isinstance(seed, dict):
        try:
            bit_generator = getattr(np.random, seed["bit_generator"])()
            bit_generator.state = seed
        except (KeyError, AttributeError, TypeError, ValueError) as err:
            raise TypeError(f"seed is a dict but not a generator state recorded by seed_record: {err}") from None
        return np.random.Generator(bit_generator)
    if seed is None or isinstance(seed, (int, np.integer)):
        return np.random.default_rng(seed)
    raise TypeError(f"seed must be an int, a numpy Generator, a seed record or None, got {type(seed).__name__}")


def seed_record(seed):
    """What reproduces a run given ``seed``: call it before the generator is used.

    Parameters
    ----------
    seed : int, numpy.random.Generator, dict or None

    Returns
    -------
    int or dict
        The integer itself; for a Generator, its bit generator's state at this moment
        (a JSON-serialisable dict that :func:`as_generator` turns back into a generator in
        that state); for ``None``, fresh OS entropy as an int. Passing the record as the
        ``seed`` of the same call repeats the run exactly.

    Examples
    --------
    >>> rng = np.random.default_rng(5)
    >>> _ = rng.random(3)
    >>> record = seed_record(rng)
    >>> bool(as_generator(record).random() == rng.random())
    True
    """
    if isinstance(seed, np.random.Generator):
        return seed.bit_generator.state
    if isinstance(seed, dict):
        as_generator(seed)  # validates it
        return seed
    if seed is None:
        return int(np.random.SeedSequence().entropy)
    if isinstance(seed, (int, np.integer)):
        return int(seed)
    raise TypeError(f"seed must be an int, a numpy Generator, a seed record or None, got {type(seed).__name__}")


def random_start(seed):
    """The generator a stochastic function draws from, and the record that repeats the call.

    A Generator passed in is used (and advanced) as is; its state on entry is recorded.
    Every other seed is turned into its record first, so that ``None`` (fresh entropy) is
    reproducible too.

    Returns
    -------
    rng : numpy.random.Generator
    record : int or dict
        See :func:`seed_record`.
    """
    record = seed_record(seed)
    return (seed if isinstance(seed, np.random.Generator) else as_generator(record)), record


def as_finite_array(value, name, shape=None, ndim=None):
    """Convert ``value`` to a float array and check that it is finite.

    Parameters
    ----------
    value : array_like
        The data.
    name : str
        Argument name used in error messages.
    shape : tuple of (int or None), optional
        Required shape; ``None`` entries match any length.
    ndim : int, optional
        Required number of dimensions (ignored when ``shape`` is given).

    Returns
    -------
    ndarray of float

    Raises
    ------
    ValueError
        If the array has the wrong shape or contains NaN or inf.
    """
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} must be a numeric array: {err}") from None
    if shape is not None:
        if array.ndim != len(shape) or any(
            want is not None and have != want for have, want in zip(array.shape, shape)
        ):
            expected = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
            raise ValueError(f"{name} must have shape {expected}, got {array.shape}")
    elif ndim is not None and array.ndim != ndim:
        raise ValueError(f"{name} must be {ndim}-dimensional, got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} contains NaN or inf")
    return array


def as_symmetric_matrix(value, name, size=None, rtol=1e-9):
    """Check that ``value`` is a finite, square, symmetric matrix and return it symmetrised.

    Raises
    ------
    ValueError
        If it is not square, not of the required size, not finite or not symmetric.
    """
    matrix = as_finite_array(value, name, ndim=2)
    if matrix.size == 0:
        raise ValueError(f"{name} must be a non-empty square matrix, got shape {matrix.shape}")
    if matrix.shape[0] != matrix.shape[1]:
        raise ValueError(f"{name} must be square, got shape {matrix.shape}")
    if size is not None and matrix.shape[0] != size:
        raise ValueError(f"{name} must be {size}x{size}, got {matrix.shape}")
    scale = max(np.max(np.abs(matrix)), np.finfo(float).tiny)
    if np.max(np.abs(matrix - matrix.T)) > rtol * scale:
        raise ValueError(f"{name} must be symmetric")
    return 0.5 * (matrix + matrix.T)


def as_positive_definite(value, name, size=None):
    """Check that ``value`` is a symmetric positive-definite matrix.

    Returns
    -------
    matrix : ndarray, shape (n, n)
        The symmetrised matrix.

    Raises
    ------
    ValueError
        If the matrix is not symmetric positive definite (Cholesky fails).
    """
    matrix = as_symmetric_matrix(value, name, size)
    try:
        np.linalg.cholesky(matrix)
    except np.linalg.LinAlgError:
        smallest = np.linalg.eigvalsh(matrix)[0]
        raise ValueError(
            f"{name} must be positive definite (smallest eigenvalue {smallest:.3g})"
        ) from None
    return matrix


def as_positive_definite_stack(value, name, count, size):
    """Check a stack of symmetric positive-definite matrices, shape (count, size, size).

    Raises
    ------
    ValueError
        Naming the first offending index, e.g. ``P[7] must be positive definite``.
    """
    stack = as_finite_array(value, name, shape=(count, size, size))
    return np.stack([as_positive_definite(m, f"{name}[{k}]") for k, m in enumerate(stack)])


def read_only(array):
    """A read-only array with ``array``'s values that no other reference can change.

    ``array`` itself is returned when it and every base below it are already read-only
    (slices of frozen arrays are shared, not copied); otherwise a read-only copy, so that
    freezing never locks the caller's own array and a view cannot be changed through its
    base.
    """
    base = array
    while isinstance(base, np.ndarray):
        if base.flags.writeable:
            array = np.array(array)
            break
        base = base.base
    array.setflags(write=False)
    return array


def frozen_array(value, dtype=float):
    """``value`` as a read-only array of ``dtype`` (None stays None); see :func:`read_only`."""
    if value is None:
        return None
    return read_only(np.asarray(value, dtype=dtype))
