# edlfunnel: two commands, both of which set up .venv from requirements.txt.
#   make book   execute every notebook (full parameters) and build book/_build/html
#   make test   run the test suite, then build the book in quick mode (CI)

PYTHON_BOOTSTRAP := $(shell command -v python3.11 || command -v python3)
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

# Keep the venv's own kernelspec ahead of any user-level one.
export JUPYTER_PREFER_ENV_PATH := 1
# The SDPs are small dense kernels: OpenBLAS threads only contend for the two cores.
# Measured on this machine (entry funnel, 120 knots): 0.13 s per knot with one thread,
# 4.5 s per knot with the default threads while another process was busy.
export OPENBLAS_NUM_THREADS := 1

.PHONY: all test book venv clean

all: test

venv: $(STAMP)

$(PY):
	$(PYTHON_BOOTSTRAP) -m venv $(VENV)

# Reinstalled whenever requirements.txt or pyproject.toml is newer than the stamp.
$(STAMP): requirements.txt pyproject.toml | $(PY)
	$(PY) -m pip install -r requirements.txt
	$(PY) -m ipykernel install --sys-prefix --name python3 --display-name "Python 3 (edlfunnel)"
	touch $@

# The notebooks run once, in the quick book build (which fails on any cell error); their
# papermill smoke tests in tests/test_notebooks.py are deselected here to avoid running
# every chapter twice (run them with `.venv/bin/python -m pytest -m notebooks`).
test: $(STAMP)
	MPLBACKEND=Agg $(PY) -m pytest -q -m "not notebooks"
	$(PY) scripts/build_book.py --quick

book: $(STAMP)
	$(PY) scripts/build_book.py

clean:
	rm -rf $(VENV) book/_build book/status.md book/chapters/*.ipynb .pytest_cache
	find . -name __pycache__ -type d -prune -exec rm -rf {} +
	find . -name '*.egg-info' -type d -prune -exec rm -rf {} +
