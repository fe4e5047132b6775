# The two quick-start commands: `make demo` (the main job) and `make test` (the whole suite).
# Both first run `setup`, which installs the system packages the build needs when they are
# missing: as root with apt-get, otherwise it stops and prints the command to run.

SYSTEM_PACKAGES := libclang-dev pkg-config libfontconfig1-dev fonts-dejavu-core python3-venv
CARGO ?= cargo

.PHONY: setup test-setup demo experiment serve test check

setup:
	@missing=""; \
	for p in $(SYSTEM_PACKAGES); do \
	  dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q "install ok installed" || missing="$$missing $$p"; \
	done; \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = 0 ]; then \
	    echo "setup: installing$$missing"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing; \
	  else \
	    echo "setup: missing system packages:$$missing"; \
	    echo "run:   sudo apt-get install -y$$missing"; \
	    exit 1; \
	  fi; \
	fi
	@command -v $(CARGO) >/dev/null || { echo "setup: cargo not found; install Rust from https://rustup.rs"; exit 1; }

# One 3-D UBO study with the collision penalty on the mug, against a server started in-process:
# progress bar, best grasp printed, ubo-demo/best-grasp.png and ubo-demo/convergence.png.
demo: setup
	$(CARGO) run --release -p grasp-sim -- demo --out ubo-demo

# The paper's experiments (Table 1, Figures 2-4, best grasps) into results/.
experiment: setup
	$(CARGO) run --release -p grasp-sim -- experiment --out results

serve: setup
	$(CARGO) run --release --bin ubo -- serve

# What only the tests need: PostgreSQL's server binaries (the tests start their own server).
test-setup:
	@if ! command -v initdb >/dev/null && ! ls /usr/lib/postgresql/*/bin/initdb >/dev/null 2>&1; then \
	  if [ "$$(id -u)" = 0 ]; then \
	    echo "setup: installing postgresql (for the PostgreSQL backend's tests)"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq postgresql; \
	  else \
	    echo "setup: PostgreSQL not found; its tests will be skipped (sudo apt-get install -y postgresql)"; \
	  fi; \
	fi

# The Rust suite (it builds target/debug/ubo; the PostgreSQL variants of the HTTP tests on a
# throwaway server), then the Python client's tests against that binary in a virtual
# environment (target/python-venv).
test: setup test-setup
	$(CARGO) test --workspace
	bash clients/python/run-tests.sh

check: setup
	$(CARGO) fmt --all -- --check
	$(CARGO) fmt --manifest-path benches/egobox/Cargo.toml -- --check
	$(CARGO) clippy --workspace --all-targets -- -D warnings
