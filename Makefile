# insitu: `make run` starts the whole system on the embedded default; `make test` runs the suite.
# Both create .venv and install the project when it is missing or pyproject.toml changed.

PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
# The dashboard's browser libraries (three.js), exactly as package-lock.json pins them; served from node_modules/.
WEB_STAMP := node_modules/.installed-stamp
export YOLO_OFFLINE := 1

.PHONY: run test lint bench install

install: $(STAMP) $(WEB_STAMP)

$(WEB_STAMP): package.json package-lock.json
	npm ci --ignore-scripts --no-audit --no-fund
	touch $(WEB_STAMP)

# Ultralytics pulls opencv-python, which clashes with opencv-python-headless over the `cv2` package:
# remove it and reinstall the headless build so the install ends with one OpenCV.
$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q -e '.[dev]'
	$(BIN)/pip uninstall -y -q opencv-python || true
	$(BIN)/pip install -q --force-reinstall --no-deps \
	  "opencv-python-headless==$$($(BIN)/pip show opencv-python-headless | sed -n 's/^Version: //p')"
	touch $(STAMP)

run: $(STAMP) $(WEB_STAMP)
	$(BIN)/insitu db upgrade
	$(BIN)/insitu serve --embedded

test: $(STAMP) $(WEB_STAMP)
	$(BIN)/python -m pytest -q -p no:cacheprovider --durations=25

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
