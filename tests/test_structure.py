"""The house keeps one copy of each idea: checks of the structure itself (the layers are in test_imports)."""

import pathlib
import re

SRC = pathlib.Path(__file__).resolve().parents[1] / "src" / "edlfunnel"

#: The RK4 weights (k₁ + 2k₂ + 2k₃ + k₄) / 6, however the stages are named.
RK4_COMBINATION = re.compile(r"\+ 2(\.0)? ?\* ?[\w\[\]]+ ?\+ 2(\.0)? ?\* ")


def rk4_combinations(root):
    return [(path.relative_to(root).as_posix(), number)
            for path in sorted(root.rglob("*.py"))
            for number, line in enumerate(path.read_text().splitlines(), 1) if RK4_COMBINATION.search(line)]


def test_one_rk4_serves_every_arithmetic():
    # Rollouts, the tracking closed loop, its Taylor models and the trajectory optimiser's
    # derivatives all run trajectory.rk4_stages: the weights are written once.
    found = rk4_combinations(SRC)
    assert [path for path, _ in found] == ["trajectory.py"], found


def test_the_rk4_finder_finds_a_copy(tmp_path):
    (tmp_path / "a.py").write_text("x = x + (h / 6) * (k1 + 2 * k2 + 2 * k3 + k4)\n")
    (tmp_path / "b.py").write_text("y = a + 2 * b\n")
    assert rk4_combinations(tmp_path) == [("a.py", 1)]
