"""Taylor models: the polynomial part is the Taylor polynomial, and the remainder really bounds the rest."""

import math

import numpy as np
import pytest
import sympy as sp

from edlfunnel.taylor_models import FUNCTIONS, TaylorModelSpace, compile_expressions, cos, exp, log, sin, sqrt, tan


def box_points(rng, q, count=20_000):
    return rng.uniform(-1.0, 1.0, (count, q))


def ball_points(rng, sizes, count=20_000):
    blocks = []
    for size in sizes:
        direction = rng.standard_normal((count, size))
        direction /= np.linalg.norm(direction, axis=1, keepdims=True)
        blocks.append(direction * rng.random((count, 1)) ** (1.0 / size))
    return np.concatenate(blocks, axis=1)


def encloses(model, exact, points):
    """|φ − p| ≤ ε at every point, for a batch of one."""
    gap = np.abs(exact(points) - model(points)[:, 0])
    return float(gap.max()), float(model.remainder[0])


CASES = [
    ("exp", lambda y: exp(0.4 * y[0] - 0.2 * y[1]), lambda p: np.exp(0.4 * p[:, 0] - 0.2 * p[:, 1])),
    ("sin", lambda y: sin(1.0 + 0.5 * y[0] * y[1]), lambda p: np.sin(1.0 + 0.5 * p[:, 0] * p[:, 1])),
    ("cos", lambda y: cos(0.7 * y[0] + 0.3 * y[1]), lambda p: np.cos(0.7 * p[:, 0] + 0.3 * p[:, 1])),
    ("tan", lambda y: tan(0.3 * y[0] + 0.1), lambda p: np.tan(0.3 * p[:, 0] + 0.1)),
    ("log", lambda y: log(2.0 + 0.5 * y[0] - 0.3 * y[1]), lambda p: np.log(2.0 + 0.5 * p[:, 0] - 0.3 * p[:, 1])),
    ("1/x", lambda y: 1.0 / (1.5 + 0.6 * y[1]), lambda p: 1.0 / (1.5 + 0.6 * p[:, 1])),
    ("sqrt", lambda y: sqrt(1.2 + 0.5 * y[0]), lambda p: np.sqrt(1.2 + 0.5 * p[:, 0])),
    ("power", lambda y: (1.3 + 0.4 * y[0]) ** -2.5, lambda p: (1.3 + 0.4 * p[:, 0]) ** -2.5),
    ("composed", lambda y: exp(sin(y[0]) * 0.5) / (2.0 + cos(y[1])),
     lambda p: np.exp(np.sin(p[:, 0]) * 0.5) / (2.0 + np.cos(p[:, 1]))),
]


@pytest.mark.parametrize("name, build, exact", CASES, ids=[c[0] for c in CASES])
@pytest.mark.parametrize("order", [2, 4])
@pytest.mark.parametrize("balls", [None, (2,)])
def test_remainder_encloses_the_function(name, build, exact, order, balls, rng):
    space = TaylorModelSpace(2, order, balls=balls)
    model = build([space.variable(0), space.variable(1)])
    points = box_points(rng, 2) if balls is None else ball_points(rng, balls)
    gap, remainder = encloses(model, exact, points)
    assert gap <= remainder * (1 + 1e-12) + 1e-15
    # And it is a bound worth having: within a modest factor of the true gap.
    assert remainder <= 30 * gap + 1e-14


def test_polynomial_part_is_the_taylor_polynomial():
    x, y = sp.symbols("x y")
    expr = sp.exp(x) * sp.sin(y) + x**2 / (2 + y)
    space = TaylorModelSpace(2, 3)
    (model,) = compile_expressions((x, y), (expr,))(space.variable(0) * 0.5, space.variable(1) * 0.5)
    series = sp.expand(sp.series(sp.series(expr.subs({x: x / 2, y: y / 2}), x, 0, 4).removeO(), y, 0, 4).removeO())
    poly = sp.Poly(series, x, y)
    for exponent, coefficient in zip(space.exponents, model.coefficients[:, 0]):
        assert coefficient == pytest.approx(float(poly.coeff_monomial(x ** int(exponent[0]) * y ** int(exponent[1]))),
                                            abs=1e-12)


def test_polynomials_of_degree_at_most_the_order_have_zero_remainder():
    space = TaylorModelSpace(3, 3)
    a, b, c = (space.variable(i) for i in range(3))
    model = (1.0 + a * b - 2.0 * c) * (a - 0.5) + c**3 - a * b * c
    assert model.remainder[0] == 0.0
    points = np.random.default_rng(0).uniform(-1, 1, (50, 3))
    exact = (1 + points[:, 0] * points[:, 1] - 2 * points[:, 2]) * (points[:, 0] - 0.5) + points[:, 2] ** 3 \
        - points.prod(axis=1)
    np.testing.assert_allclose(model(points)[:, 0], exact, atol=1e-13)


def test_truncated_products_move_high_degrees_into_the_remainder(rng):
    space = TaylorModelSpace(2, 2)
    a, b = space.variable(0), space.variable(1)
    model = (a + b) ** 3  # degree 3: all of it is remainder at order 2
    assert np.allclose(model.coefficients, 0.0)
    gap = np.abs((box_points(rng, 2).sum(axis=1)) ** 3).max()
    assert gap <= model.remainder[0] <= 8.0 + 1e-12


def test_ball_domains_bound_linear_forms_exactly():
    space = TaylorModelSpace(4, 2, balls=(4,))
    form = sum(space.variable(i) * 0.5 for i in range(4))  # sup over the unit ball: |(.5, .5, .5, .5)| = 1
    assert form.deviation_bound()[0] == pytest.approx(1.0)
    box = TaylorModelSpace(4, 2)
    assert sum(box.variable(i) * 0.5 for i in range(4)).deviation_bound()[0] == pytest.approx(2.0)


def test_batches_are_independent_models(rng):
    space = TaylorModelSpace(2, 3, balls=(2,))
    centres = np.array([0.2, -1.0, 3.0])
    scales = np.array([0.1, 0.5, 0.05])
    batch = space.affine(centres[:, None], np.stack([np.array([[s, 0.0]]) for s in scales]))[0]
    together = sin(batch) * exp(batch)
    for i in range(3):
        single = space.affine([centres[i]], [[scales[i], 0.0]])[0]
        alone = sin(single) * exp(single)
        np.testing.assert_allclose(together.coefficients[:, i], alone.coefficients[:, 0], rtol=1e-14, atol=1e-16)
        assert together.remainder[i] == pytest.approx(alone.remainder[0], rel=1e-12)


def test_leaving_a_domain_gives_an_infinite_remainder():
    space = TaylorModelSpace(1, 2)
    wide = 0.5 + space.variable(0)  # ranges over [-0.5, 1.5]
    assert math.isinf(log(wide).remainder[0])
    assert math.isinf((1.0 / wide).remainder[0])
    with pytest.raises(ValueError, match="outside its domain"):
        log(space.constant(-1.0))


def test_unsupported_functions_are_named():
    x = sp.Symbol("x")
    with pytest.raises(ValueError, match="atan"):
        compile_expressions((x,), (sp.atan(x),))


# -- symbolic (affine) remainders ------------------------------------------------------

from edlfunnel.taylor_models import ErrorSymbols, compact_symbols, linear_image_bound  # noqa: E402


def symbolic_variables(q, order, balls=None, capacity=4096):
    space = TaylorModelSpace(q, order, balls=balls)
    return space, space.affine(np.zeros(q), np.eye(q), ErrorSymbols(capacity))


@pytest.mark.parametrize("name, build, exact", CASES, ids=[c[0] for c in CASES])
@pytest.mark.parametrize("order", [2, 4])
def test_symbolic_remainders_enclose_the_function(name, build, exact, order, rng):
    space, variables = symbolic_variables(2, order)
    model = build(variables)
    points = box_points(rng, 2)
    gap = np.abs(exact(points) - model(points)[:, 0]).max()
    assert gap <= model.remainder_bound()[0] * (1 + 1e-12) + 1e-15
    # Never looser than one interval per model (the previous arithmetic, same polynomial).
    plain = build([space.variable(0), space.variable(1)])
    np.testing.assert_allclose(model.coefficients, plain.coefficients, rtol=0, atol=0)
    assert model.remainder_bound()[0] <= plain.remainder[0] * (1 + 1e-12)


def test_an_error_minus_itself_cancels():
    # x − x: the interval form pays 2ε, the symbols cancel to the last bit.
    _, (y,) = symbolic_variables(1, 2)
    a = exp(0.8 * y)
    assert a.remainder_bound()[0] > 1e-3
    assert (a - a).remainder_bound()[0] == 0.0
    space = TaylorModelSpace(1, 2)
    b = exp(0.8 * space.variable(0))
    assert (b - b).remainder[0] == pytest.approx(2 * b.remainder[0])


def test_a_shared_error_seen_along_a_thin_direction(rng):
    # A non-normal map into a thin frame: the components φ and φ + 1e-4 y carry the same
    # truncation error of φ. The thin direction (1, −1)/1e-4 of M sees their difference,
    # which is exactly polynomial: the zonotope knows, the intervals pay 2ε / 1e-4.
    space, (y0, y1) = symbolic_variables(2, 3)
    phi = exp(0.9 * y0) * cos(0.7 * y1)
    models = [phi, phi + 1e-4 * y0]
    M = np.array([[1.0, 0.0], [1e4, -1e4]])
    G = np.stack([np.pad(m.generators[:, 0], (0, max(x.generators.shape[0] for x in models) - m.generators.shape[0]))
                  for m in models])
    intervals = np.array([m.remainder[0] for m in models])
    zonotope = linear_image_bound(M, G, intervals)
    box = float(np.linalg.norm(np.abs(M) @ np.array([m.remainder_bound()[0] for m in models])))
    points = box_points(rng, 2)
    exact = np.exp(0.9 * points[:, 0]) * np.cos(0.7 * points[:, 1])
    errors = np.stack([exact - models[0](points)[:, 0], exact + 1e-4 * points[:, 0] - models[1](points)[:, 0]])
    found = np.linalg.norm(M @ errors, axis=0).max()
    assert found <= zonotope * (1 + 1e-12)
    assert zonotope <= 1.5 * models[0].remainder_bound()[0]  # the thin direction costs nothing
    assert box > 1e3 * zonotope  # the interval form pays the worst sign in the thin direction


def test_linear_image_bound_is_exact_for_one_generator_and_never_above_the_box(rng):
    M = rng.standard_normal((3, 4))
    g = rng.standard_normal((4, 1))
    assert linear_image_bound(M, g, np.zeros(4)) == pytest.approx(np.linalg.norm(M @ g[:, 0]), rel=1e-14)
    for _ in range(20):
        G, eps = rng.standard_normal((4, 7)), rng.random(4)
        bound = linear_image_bound(M, G, eps)
        assert bound <= np.linalg.norm(np.abs(M) @ (np.abs(G).sum(axis=1) + eps)) * (1 + 1e-12)
        # and it bounds the image of every vertex of the zonotope (random signs)
        signs = rng.choice([-1.0, 1.0], (500, 7))
        deltas = rng.uniform(-1, 1, (500, 4)) * eps
        assert np.linalg.norm((G @ signs.T).T @ M.T + deltas @ M.T, axis=1).max() <= bound * (1 + 1e-12)
    assert linear_image_bound(M, np.full((4, 1), np.inf), np.zeros(4)) == math.inf


def test_compacting_symbols_keeps_the_bound_and_its_box(rng):
    space, (y0, y1) = symbolic_variables(2, 3, balls=(2,))
    models = [sin(1.0 + y0 * y1) * exp(0.5 * y0), cos(0.3 * y1 - y0) * (2.0 + y1) ** -1.5, y0 * y1]
    compacted = compact_symbols(models, keep=2)
    points = ball_points(rng, (2,))
    for before, after in zip(models, compacted):
        np.testing.assert_array_equal(before.coefficients, after.coefficients)
        # the box hull (Σ|g| + ε) is unchanged: boxed generators move into the intervals
        assert after.remainder_bound()[0] == pytest.approx(before.remainder_bound()[0], rel=1e-12)
    assert compacted[0].symbols is not models[0].symbols and compacted[0].symbols.count <= 2 + len(models)
    # and what is computed from the compacted models still encloses the function
    product = compacted[0] * compacted[1] - compacted[2]
    exact = (np.sin(1.0 + points[:, 0] * points[:, 1]) * np.exp(0.5 * points[:, 0])
             * np.cos(0.3 * points[:, 1] - points[:, 0]) * (2.0 + points[:, 1]) ** -1.5 - points.prod(axis=1))
    assert np.abs(exact - product(points)[:, 0]).max() <= product.remainder_bound()[0]


def test_a_full_symbol_table_falls_back_to_intervals(rng):
    space, (y0, y1) = symbolic_variables(2, 2, capacity=1)
    model = exp(0.6 * y0) * sin(0.5 + 0.4 * y1)  # three errors, one symbol
    assert model.symbols.count == 1 and model.remainder[0] > 0
    points = box_points(rng, 2)
    exact = np.exp(0.6 * points[:, 0]) * np.sin(0.5 + 0.4 * points[:, 1])
    assert np.abs(exact - model(points)[:, 0]).max() <= model.remainder_bound()[0]


def test_models_of_two_tables_combine_as_intervals():
    space = TaylorModelSpace(1, 2)
    a = exp(0.7 * space.affine(np.zeros(1), np.eye(1), ErrorSymbols())[0])
    b = exp(0.7 * space.affine(np.zeros(1), np.eye(1), ErrorSymbols())[0])
    difference = a - b  # the same function, but nothing says the errors are the same
    assert difference.symbols is None
    assert difference.remainder[0] == pytest.approx(a.remainder_bound()[0] + b.remainder_bound()[0])


#: A centre inside each elementary function's domain, and the numpy function it must match.
ELEMENTARY = {"exp": (0.3, np.exp), "log": (1.5, np.log), "sin": (0.7, np.sin), "cos": (0.7, np.cos),
              "tan": (0.4, np.tan), "sqrt": (1.5, np.sqrt), "sinh": (0.3, np.sinh), "cosh": (0.3, np.cosh),
              "tanh": (0.3, np.tanh)}


def test_every_elementary_function_is_tested():
    assert set(ELEMENTARY) == set(FUNCTIONS)


@pytest.mark.parametrize("name", sorted(ELEMENTARY))
@pytest.mark.parametrize("order", [2, 3, 4])
def test_elementary_models_enclose_the_function_with_a_remainder_of_order_r_plus_1(name, order, rng):
    centre, exact = ELEMENTARY[name]
    function = FUNCTIONS[name]
    space = TaylorModelSpace(1, order)
    points = box_points(rng, 1, count=5_000)
    remainders = []
    for radius in (0.1, 0.05, 0.025):
        model = function(centre + radius * space.variable(0))
        gap, remainder = encloses(model, lambda p: exact(centre + radius * p[:, 0]), points)
        assert gap <= remainder * (1 + 1e-12) + 1e-15
        remainders.append(remainder)
    # Lagrange: ε ≈ sup|f^{(R+1)}| B^{R+1} / (R+1)!, so halving B divides it by about 2^{R+1}.
    ratios = np.array(remainders[:-1]) / np.array(remainders[1:]) / 2.0 ** (order + 1)
    assert np.all((ratios > 0.8) & (ratios < 1.3)), ratios


@pytest.mark.parametrize("name", sorted(ELEMENTARY))
def test_elementary_functions_pass_numbers_to_numpy(name):
    centre, exact = ELEMENTARY[name]
    values = np.array([centre, 1.1 * centre])
    assert FUNCTIONS[name](centre) == exact(centre)
    np.testing.assert_array_equal(FUNCTIONS[name](values), exact(values))
