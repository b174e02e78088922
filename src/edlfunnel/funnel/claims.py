"""What a funnel's claim rests on: the data its certificates were computed for, and what the claim says.

A certificate proves something about one step of one problem, from given slices. A funnel
is a variant away from claiming what nobody checked (``dataclasses.replace(funnel, P=…)``),
so every claim is tied to its data here:

* when a solver assembles its result, :func:`seal` stamps every certificate with
  fingerprints (:func:`step_fingerprints`) of its own content and of what it was computed
  for: the dynamics, the
  disturbance set W, the reference and gains over the step (or over its window), the
  problem's shapes (fixed shapes), the funnel's own slices and levels it relates, the initial
  set (first step) or the goal (last step of a backward funnel), and the options that
  decide the certificate;
* :class:`~.result.Funnel` refuses any guarantee other than ``"none"`` that its data cannot
  back (:func:`claim_problems`: a missing, repeated or foreign certificate, a changed level,
  shape, reference, problem or option), and ``certified=True`` unless in addition the
  initial set lies in the first slice (forward) or the last slice in the goal (backward);
* :func:`~.verify.verify` reports the same problems and then re-derives every step
  numerically from the funnel's own arrays, on fresh samples. The fingerprints name what
  changed; the re-derivation is what makes a forged fingerprint useless.

A claim has three parts (the design note's "say which claim a result makes"): the
``guarantee`` (:data:`~.result.GUARANTEES`), what the slices mean (:data:`SLICE_MEANINGS`)
and which disturbances are covered (:data:`DISTURBANCE_MODELS`). :func:`expected_claim`
derives the last two from the method and options; the Funnel stores them and says them in
its ``message`` and repr.
"""

from __future__ import annotations

import dataclasses
import hashlib
import re

import numpy as np
from scipy.linalg import eigh

__all__ = ["SLICE_MEANINGS", "DISTURBANCE_MODELS", "expected_claim", "describe_claim", "step_fingerprints", "seal",
           "claim_problems", "containment_problem", "INITIAL_SET_RTOL"]

#: What a slice F_k means, by claim.
SLICE_MEANINGS = {
    "one-step invariant": "every state of F_k is carried into F_{k+1} by the step: a trajectory may be restarted "
                          "from any state of any slice",
    "trajectories from S1": "F_k contains the states at knot k of the trajectories that start in the initial set "
                            "S_1; a state of F_k off those trajectories may leave the next slice (not restartable)",
    "estimate": "nothing is certified: the slices are an estimate",
}

#: The disturbance sequences a claim covers, by name ("held over windows of j knots" stands
#: for every window length j ≥ 2 shorter than the flight).
DISTURBANCE_MODELS = {
    "none": "the system has no disturbance",
    "per step": "any w in W at every knot interval, held over the interval (the strongest model)",
    "held over windows of j knots": "any w in W for every window of j knot intervals, held over the window",
    "constant over the flight": "one w in W, held over the whole flight",
}

_WINDOWS = re.compile(r"held over windows of (\d+) knots")

#: Relative slack of the initial-set containment λ_max(P_1/ρ_1, M_1) ≤ 1 (round-off of the
#: generalised eigenvalue the level was computed from).
INITIAL_SET_RTOL = 1e-12

#: Relative slack of a certificate's stored level against the funnel's (both are the same float).
LEVEL_RTOL = 1e-12


def expected_claim(method, guarantee, options, problem, n_knots):
    """The slice meaning and disturbance model a funnel of this method and options claims.

    Parameters
    ----------
    method : str
    guarantee : str
    options : object or None
    problem : FunnelProblem or None
    n_knots : int

    Returns
    -------
    slice_meaning : str
        A key of :data:`SLICE_MEANINGS`.
    disturbance_model : str
        ``"none"``, ``"per step"``, ``"held over windows of j knots"`` (j written out) or
        ``"constant over the flight"``.
    """
    p = problem.system.p if problem is not None else 0
    wrap = None
    if method == "sampling_sos" and getattr(options, "shapes", "fixed") == "optimized":
        wrap = getattr(options, "wrap_steps", None) or 1
    if method == "monte_carlo":
        # Every sample holds its w along its trajectory, or over windows of its options.
        held = getattr(options, "disturbance_window", None)
        disturbance = ("constant over the flight" if held is None or held >= n_knots - 1 else
                       "per step" if held == 1 else f"held over windows of {held} knots")
    elif wrap is not None and wrap > 1:
        disturbance = "constant over the flight" if wrap >= n_knots - 1 else f"held over windows of {wrap} knots"
    else:
        disturbance = "per step"
    if p == 0:
        disturbance = "none"
    if guarantee == "none":
        meaning = "estimate"
    elif wrap is not None and wrap > 1:
        meaning = "trajectories from S1"
    else:
        meaning = "one-step invariant"
    return meaning, disturbance


def describe_claim(slice_meaning, disturbance_model):
    """The claim's slice meaning and disturbance model as a clause for a message."""
    slices = {"one-step invariant": "slices one-step invariant (restartable)",
              "trajectories from S1": "slices contain the trajectories from S_1 only (not restartable)",
              "estimate": "slices are an estimate"}[slice_meaning]
    if disturbance_model == "none":
        return slices
    window = _WINDOWS.fullmatch(disturbance_model)
    disturbance = {"per step": "w in W per step (a new one at every knot)",
                   "constant over the flight": "w in W constant over the flight"}.get(
        disturbance_model, f"w in W held over windows of {window.group(1)} knots" if window else disturbance_model)
    return f"{slices}; {disturbance}"


def check_disturbance_model(value):
    """Raise ValueError unless ``value`` is one of the forms of :data:`DISTURBANCE_MODELS`."""
    window = _WINDOWS.fullmatch(value) if isinstance(value, str) else None
    if not (value in ("none", "per step", "constant over the flight") or (window and int(window.group(1)) >= 2)):
        raise ValueError(f"disturbance_model must be 'none', 'per step', 'held over windows of j knots' (j >= 2) "
                         f"or 'constant over the flight', got {value!r}")


def _digest(*values):
    """Hex digest of arrays or numbers (shape and bytes of each, as float64)."""
    h = hashlib.blake2b(digest_size=12)
    for value in values:
        array = np.ascontiguousarray(np.asarray(value, dtype=float))
        h.update(repr(array.shape).encode())
        h.update(array.tobytes())
    return h.hexdigest()


#: The options that decide a certificate, by options type (``remainder`` is resolved).
_CERTIFICATE_OPTIONS = {
    "SamplingSOSOptions": ("direction", "stage", "order", "shapes", "wrap_steps", "substeps", "bounds_remainder",
                           "interior", "disturbance_sampling", "d", "basis"),
    "MultiplierSOSOptions": ("order", "multiplier_degree_used"),
}


def _options_record(options):
    names = _CERTIFICATE_OPTIONS.get(type(options).__name__, ())
    return tuple((name, repr(getattr(options, name))) for name in names)


def _certificate_digest(certificate):
    """Digest of a certificate's own content (everything but its fingerprints)."""
    values = []
    for item in dataclasses.fields(certificate):
        if item.name == "computed_for":
            continue
        value = getattr(certificate, item.name)
        if item.name == "basis" and value is not None:
            value = (value.family, value.exponents, value.blocks)
        values.append((item.name, value))
    h = hashlib.blake2b(digest_size=12)

    def feed(value):
        if isinstance(value, np.ndarray):
            h.update(repr((value.shape, value.dtype.str)).encode())
            h.update(np.ascontiguousarray(value).tobytes())
        elif isinstance(value, (tuple, list)):
            h.update(b"(")
            for entry in value:
                feed(entry)
            h.update(b")")
        else:
            h.update(repr(value).encode())

    feed(values)
    return h.hexdigest()


def _window(certificate):
    anchor = getattr(certificate, "anchor", None)
    return certificate.knot if anchor is None else int(anchor)


def step_fingerprints(problem, P, rho, options, certificate):
    """Fingerprints of everything a certificate of step k → k + 1 was computed for (module docstring).

    Parameters
    ----------
    problem : FunnelProblem
    P : ndarray, shape (N, n, n)
    rho : ndarray, shape (N,)
        The funnel's shapes and levels.
    options : SamplingSOSOptions or MultiplierSOSOptions
    certificate : StepCertificate or MultiplierCertificate
        Its ``knot`` and, for a multi-step certificate, ``anchor``.

    Returns
    -------
    dict
        Component name → fingerprint (str; the options as their values).
    """
    k, a = certificate.knot, _window(certificate)
    ref, N = problem.reference, problem.n_knots
    fixed = getattr(certificate, "shape", None) is None
    record = {
        "certificate": _certificate_digest(certificate),
        "dynamics": problem.system.fingerprint,
        "disturbance set": _digest(problem.disturbance_set.matrix) if problem.disturbance_set is not None else "",
        "reference": _digest(ref.t[a : k + 2], ref.x[a : k + 2], ref.u[a : k + 1]),
        "gains": _digest(problem.K[a : k + 1]),
        "options": repr(_options_record(options)),
    }
    if fixed:
        record["problem shapes"] = _digest(problem.P[k : k + 2])
    else:
        # The funnel's own slices the certificate relates: its window's first and its next.
        record[f"slice {a}"] = _digest(P[a], rho[a])
        record[f"slice {k + 1}"] = _digest(P[k + 1], rho[k + 1])
    backward = getattr(options, "direction", "forward") == "backward"
    if not backward and a == 0:
        record["initial set"] = _digest(problem.initial_set.matrix)
    if backward and k == N - 2:
        goal = options.goal
        record["goal"] = _digest(goal.matrix if hasattr(goal, "matrix") else goal)
    return record


def seal(certificates, problem, P, rho, options):
    """The certificates stamped with :func:`step_fingerprints` (what a solver calls when it assembles its Funnel)."""
    return tuple(dataclasses.replace(c, computed_for=step_fingerprints(problem, P, rho, options, c))
                 for c in certificates)


_WHAT_CHANGED = {
    "certificate": "the certificate itself changed after the solve (its Gram matrices, bounds, basis or levels)",
    "dynamics": "the problem's dynamics are not those certified",
    "disturbance set": "the problem's disturbance set W is not the one certified",
    "reference": "the problem's reference over the step is not the one certified",
    "gains": "the problem's gains over the step are not those certified",
    "problem shapes": "the problem's shapes P_k, P_k+1 are not those certified",
    "initial set": "the problem's initial set is not the one certified",
    "goal": "the goal is not the one certified",
}


def _options_change(stored, current):
    before = dict(_parse_options_record(stored))
    after = dict(current)
    changed = [f"{name} {before.get(name)} -> {after.get(name)}" for name in sorted(set(before) | set(after))
               if before.get(name) != after.get(name)]
    return "the options differ from those certified (" + ", ".join(changed) + ")"


def _parse_options_record(text):
    """The (name, repr) pairs of a stored options record (written by :func:`step_fingerprints`)."""
    import ast

    try:
        return tuple(ast.literal_eval(text))
    except (ValueError, SyntaxError):
        return ()


def _step_label(k):
    return f"step {k} -> {k + 1}"


def containment_problem(funnel):
    """Why the funnel's first slice does not contain S_1 (forward) or its last is not inside the goal; None if it does."""
    problem, options = funnel.problem, funnel.options
    if getattr(options, "direction", "forward") == "backward":
        goal = options.goal
        if hasattr(goal, "matrix"):
            ratio = float(funnel.rho[-1] * eigh(goal.matrix, funnel.P[-1], eigvals_only=True)[-1])
            detail = f"max over F_N of the goal's form is {ratio:.6g} > 1"
        else:
            ratio = float(funnel.rho[-1] / goal)
            detail = f"rho_N = {funnel.rho[-1]:.6g} exceeds the goal level {goal:.6g}"
        if not ratio <= 1.0 + INITIAL_SET_RTOL:
            return funnel.n_knots - 1, f"knot {funnel.n_knots - 1}: the last slice is not inside the goal ({detail})"
        return None
    # max over S_1 of the slice's form ½ x̄ᵀ (P_1/ρ_1) x̄ is λ_max(P_1/ρ_1, M_1).
    ratio = float(eigh(funnel.P[0] / funnel.rho[0], problem.initial_set.matrix, eigvals_only=True)[-1])
    if not ratio <= 1.0 + INITIAL_SET_RTOL:
        return 0, (f"knot 0: the initial set S_1 is not inside slice 0 (max of V_0/rho_0 over S_1 is {ratio:.6g} > 1): "
                   "the first slice or the problem's initial set changed")
    return None


def claim_problems(funnel, check_guarantee=True):
    """Everything that keeps a funnel's certificates from backing its guarantee, as (knot, message) pairs.

    Checks the method and options against the guarantee, the certificates (one per step, in
    knot order, of the right kind and window), their levels and the problem's arrays
    against the funnel's, and every fingerprint (:func:`step_fingerprints`). Does not check
    S_1 ⊆ F_1 (:func:`containment_problem`) nor re-derive any step (:func:`~.verify.verify`).

    Parameters
    ----------
    funnel : Funnel
    check_guarantee : bool
        Also check that the options back the funnel's guarantee label (:func:`~.verify.verify`
        does not for a variant that claims nothing).

    Returns
    -------
    list of (int or None, str)
        The knot each problem is at (None for the whole funnel) and a message naming it and
        what changed. Empty when the certificates back the guarantee.
    """
    from .options import MultiplierSOSOptions, SamplingSOSOptions

    method, options, problem, guarantee = funnel.method, funnel.options, funnel.problem, funnel.guarantee
    N = funnel.n_knots
    if method not in ("sampling_sos", "multiplier_sos"):
        return [(None, f"guarantee={guarantee!r} needs the certificates of an SOS solver; a {method!r} funnel "
                       "carries none (its guarantee is 'none')")]
    kind = SamplingSOSOptions if method == "sampling_sos" else MultiplierSOSOptions
    if not isinstance(options, kind):
        return [(None, f"guarantee={guarantee!r}: a {method!r} funnel needs its {kind.__name__} (got "
                       f"{type(options).__name__})")]
    from .problem import FunnelProblem

    if not isinstance(problem, FunnelProblem):
        return [(None, f"guarantee={guarantee!r} needs the problem the certificates were computed for (got "
                       f"problem={type(problem).__name__})")]
    if method == "multiplier_sos":
        backed = "first-order condition"
    elif options.stage == "paper":
        backed = "first-order condition"
    else:
        backed = "exact step" if options.bounds_remainder else "Taylor model"
    problems = []
    if check_guarantee and guarantee != backed:
        why = (f"stage={options.stage!r}, remainder={options.bounds_remainder}" if method == "sampling_sos"
               else "the multiplier method")
        problems.append((None, f"guarantee={guarantee!r} is not what these options certify ({backed!r}: {why})"))
    if problem.n_knots != N:
        return problems + [(None, f"the funnel has {N} knots, the problem {problem.n_knots}: its certificates cannot "
                                  "be those of this problem")]
    if not np.array_equal(problem.t, funnel.t):
        k = int(np.flatnonzero(problem.t != funnel.t)[0])
        return problems + [(k, f"knot {k}: the funnel's knot times are not the problem's (t[{k}] = {funnel.t[k]:.6g} "
                               f"against {problem.t[k]:.6g})")]
    ref, own = problem.reference, funnel.reference
    if not np.array_equal(own.t, funnel.t):
        return problems + [(None, "the funnel's reference times are not its knot times t")]
    moved = np.flatnonzero(~(np.all(own.x == ref.x, axis=1) & np.all(own.u == ref.u, axis=1)))
    if moved.size:
        k = int(moved[0])
        problems.append((k, f"knot {k}: the funnel's reference is not the problem's, the one certified (state off by "
                            f"{np.max(np.abs(own.x[k] - ref.x[k])):.3g}, at {moved.size} knot(s))"))
    optimized = method == "sampling_sos" and options.shapes == "optimized"
    if not optimized:
        changed = np.flatnonzero(np.any(funnel.P != problem.P, axis=(1, 2)))
        if changed.size:
            k = int(changed[0])
            scale = float(np.max(np.abs(funnel.P[k] - problem.P[k])) / np.max(np.abs(problem.P[k])))
            problems.append((k, f"knot {k}: P[{k}] is not the problem's P[{k}], the shape certified (relative change "
                                f"{scale:.3g}, at {changed.size} knot(s)); fixed-shape slices are the problem's shapes"))
    from .result import MultiplierCertificate, StepCertificate

    certificate_type = StepCertificate if method == "sampling_sos" else MultiplierCertificate
    knots = [getattr(c, "knot", None) for c in funnel.certificates]
    expected = list(range(N - 1))
    if knots != expected:
        counts = {k: knots.count(k) for k in set(knots)}
        missing = [k for k in expected if k not in counts]
        repeated = sorted(k for k, c in counts.items() if c > 1 and k is not None)
        foreign = sorted(k for k in counts if k not in expected and k is not None)
        parts = []
        if missing:
            parts.append(f"no certificate for step(s) {_knot_list(missing)}")
        if repeated:
            parts.append(f"repeated certificate(s) for step(s) {_knot_list(repeated)}")
        if foreign:
            parts.append(f"certificate(s) for step(s) {_knot_list(foreign)} that the funnel does not have")
        if not parts:
            parts.append("the certificates are not in knot order")
        first = (missing + repeated + foreign + [None])[0]
        problems.append((first, f"the funnel has {N - 1} steps and {len(knots)} certificates: " + "; ".join(parts)))
    current_options = _options_record(options)
    wrap = (options.wrap_steps or 1) if optimized else 1
    for index, certificate in enumerate(funnel.certificates):
        if not isinstance(certificate, certificate_type):
            problems.append((None, f"certificate {index} is a {type(certificate).__name__}, not the "
                                   f"{certificate_type.__name__} of a {method!r} funnel"))
            continue
        k = certificate.knot
        if not (isinstance(k, (int, np.integer)) and 0 <= k < N - 1) or knots.count(k) > 1:
            continue  # reported above
        label = _step_label(k)
        if method == "sampling_sos" and (certificate.shape is not None) != optimized:
            problems.append((k, f"{label}: a {'shape-optimised' if certificate.shape is not None else 'fixed-shape'} "
                                f"certificate in a funnel with shapes={options.shapes!r}"))
            continue
        start = k
        if optimized:
            start = _window(certificate)
            if start != (k // wrap) * wrap:
                problems.append((k, f"{label}: the certificate bounds the image of slice {start}, but with "
                                    f"wrap_steps={wrap} step {k} belongs to the window from knot {(k // wrap) * wrap}"))
                continue
        for j, stored in ((start, certificate.level_from), (k + 1, certificate.level_to)):
            level = funnel.rho[j]
            if not abs(stored - level) <= LEVEL_RTOL * abs(level):
                problems.append((k, f"{label}: the certificate was computed for rho[{j}] = {stored:.6g}, the funnel "
                                    f"has rho[{j}] = {level:.6g} (a level changed after the solve)"))
        stored = dict(certificate.computed_for)
        if not stored:
            problems.append((k, f"{label}: the certificate records no fingerprint of the data it was computed for"))
            continue
        current = step_fingerprints(problem, funnel.P, funnel.rho, options, certificate)
        for name in sorted(set(stored) | set(current)):
            if stored.get(name) == current.get(name):
                continue
            if name == "options":
                problems.append((k, f"{label}: {_options_change(stored.get(name, '()'), current_options)}"))
            elif name.startswith("slice "):
                j = name.split()[1]
                problems.append((k, f"{label}: the funnel's slice {j} (P[{j}], rho[{j}]) is not the one the "
                                    "certificate was computed for (a shape or level changed after the solve)"))
            else:
                problems.append((k, f"{label}: {_WHAT_CHANGED.get(name, f'the {name} is not the one certified')}"))
        if funnel.success and not getattr(certificate, "checked", True):
            problems.append((k, f"{label}: success=True, but this step's certificate failed its own check"))
    return problems


def _knot_list(knots):
    knots = sorted(knots)
    if len(knots) > 6:
        return ", ".join(str(k) for k in knots[:3]) + f", … ({len(knots)} in all)"
    return ", ".join(str(k) for k in knots)
