# The two quick-start commands: `make demo` (the main job) and `make test` (the whole suite).
# Both first run `setup`, which installs the system packages the build needs when they are
# missing: as root with apt-get, otherwise it stops and prints the command to run.

SYSTEM_PACKAGES := libclang-dev pkg-config libfontconfig1-dev fonts-dejavu-core
CARGO ?= cargo

.PHONY: setup demo serve test check bench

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

demo: setup
	$(CARGO) run --release --bin ubo -- serve

serve: setup
	$(CARGO) run --release --bin ubo -- serve

test: setup
	$(CARGO) test --workspace

check: setup
	$(CARGO) fmt --all -- --check
	$(CARGO) clippy --workspace --all-targets -- -D warnings
