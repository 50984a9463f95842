# rigsync: the front door. `make help` lists the targets.
SHELL := /bin/bash
TOP := $(abspath .)
VENV := $(TOP)/.venv
PY := $(VENV)/bin/python
BUILD := $(TOP)/build
LCM_DIR_CMD = $$($(PY) -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')/lib/lcm/cmake
JOBS ?= $(shell nproc)
PREFIX ?= /usr/local
DESTDIR ?=
FUZZ_SECONDS ?= 300
TEST_FUZZ_SECONDS ?= 4
BUSY ?= $(shell nproc)
# make demo: its folder (log, truth files, process logs), given to the user who ran sudo
DEMO_OUT ?= $(BUILD)/demo/$(shell date +%Y%m%d-%H%M%S)

export PATH := $(VENV)/bin:$(PATH)

.PHONY: firmware all build deps test test-loaded test-unit test-py demo bench fuzz install deb deb-install-test appliance-test clean help soak lint format format-check

all: build

help:
	@echo "rigsync make targets:"
	@echo "  make deps     install Debian packages and the Python venv (.venv) when missing"
	@echo "  make          build everything into build/ (services in build/bin/)"
	@echo "  make test     deps + build + every test that runs on this machine (ctest, short fuzz, pytest),"
	@echo "               then each step's time, the load average and the total"
	@echo "  make test-loaded  the same suite while BUSY busy processes load the CPUs (default: one a core,"
	@echo "               $(BUSY) here); they are stopped at the end, pass or fail"
	@echo "  make demo     deps + build + the trolley run, whole rig simulated (60 s of rig); log, TRUTH, plots in DEMO_OUT"
	@echo "               (default build/demo/DATE, given to the sudo user; socket buffers raised for the run only)"
	@echo "  make soak     the whole simulated rig at full rates for DURATION s (default 1800): per channel sent vs"
	@echo "               recorded, RSS/fds flat, CPU per service, IMU error on GPS time, one table (SOAK_OUT)"
	@echo "  make bench    print the timing, throughput and CPU figures (p99 against targets), with the load average"
	@echo "  make firmware cross-build the sync board's STM32F4 image (build/firmware-stm32f4/), print its size"
	@echo "  make fuzz     run the libFuzzer targets for FUZZ_SECONDS (default $(FUZZ_SECONDS)) each, then the Python"
	@echo "               ones (hypothesis) for as long; make test runs TEST_FUZZ_SECONDS ($(TEST_FUZZ_SECONDS)) each"
	@echo "  make install  install into DESTDIR/PREFIX (default $(PREFIX))"
	@echo "  make deb      a Debian package of the install (build/deb/*.deb), lintian-checked"
	@echo "  make deb-install-test  that package installed on a clean Debian 12 root (mmdebstrap) and checked there"
	@echo "  make appliance-test  that package booted as the appliance under qemu (KVM, else TCG), simulated sensors: target, services"
	@echo "               ready, log growing, kill -9 restarted, status page, lcm-spy types (image cached in build/appliance)"
	@echo "  make clean    remove build/ (keeps .venv)"
	@echo "  make lint     ruff check of tools/ and tests/ (rules in tools/pyproject.toml)"
	@echo "  make format   clang-format the C/C++ lines changed against FORMAT_BASE (default HEAD), not whole files"
	@echo "  make format-check  print what \`make format\` would change; fails when it would change anything"

deps:
	@bash tools/setup/deps.sh

firmware:
	$(MAKE) --no-print-directory -C firmware/port/stm32f4 BUILD=$(BUILD)/firmware-stm32f4

$(BUILD)/CMakeCache.txt:
	@$(MAKE) --no-print-directory deps
	cmake -S . -B $(BUILD) -DCMAKE_BUILD_TYPE=RelWithDebInfo -Dlcm_DIR=$(LCM_DIR_CMD) \
	  -DCMAKE_INSTALL_PREFIX=$(PREFIX)

build: $(BUILD)/CMakeCache.txt
	cmake --build $(BUILD) -j $(JOBS)

test: deps build
	$(PY) tests/suite.py --build $(BUILD) --jobs $(JOBS) --fuzz-seconds $(TEST_FUZZ_SECONDS) --make "$(MAKE)"

test-loaded: deps build
	$(PY) tests/suite.py --build $(BUILD) --jobs $(JOBS) --fuzz-seconds $(TEST_FUZZ_SECONDS) --make "$(MAKE)" \
	  --busy $(BUSY)

demo: deps build
	$(PY) -m rigsync.cli sim --duration 60 --out "$(DEMO_OUT)"

# the whole simulated rig at full rates for DURATION s: sent vs recorded, RSS/fds, CPU, IMU error (one table)
DURATION ?= 1800
SOAK_OUT ?= $(BUILD)/soak/$(shell date +%Y%m%d-%H%M%S)
soak: deps build
	$(PY) tests/bench/soak.py --duration $(DURATION) --out "$(SOAK_OUT)"

bench: deps build
	$(PY) tests/bench/bench_all.py $(BENCH)

fuzz: deps
	cmake -S . -B $(BUILD)-fuzz -DCMAKE_C_COMPILER=clang -DCMAKE_CXX_COMPILER=clang++ \
	  -DRIGSYNC_FUZZ=ON -Dlcm_DIR=$(LCM_DIR_CMD)
	cmake --build $(BUILD)-fuzz -j $(JOBS) --target fuzz_targets
	PYTHON=$(PY) bash tests/fuzz/run.sh $(BUILD)-fuzz $(FUZZ_SECONDS)

# where make install puts what (systemd searches PREFIX/lib/{systemd/system,sysusers.d,tmpfiles.d} for
# PREFIX /usr and /usr/local); the units are templated with the real paths (systemd/README.md, "Installing")
UNITDIR ?= $(PREFIX)/lib/systemd/system
PKGLIBDIR := $(PREFIX)/lib/rigsync
SUBST := sed -e 's|@BINDIR@|$(PREFIX)/bin|g' -e 's|@PKGLIBDIR@|$(PKGLIBDIR)|g' -e 's|@DATADIR@|$(PREFIX)/share|g'
# an /etc file the rig already has is kept (it holds the rig's own settings)
INSTALL_CONF = test -e $(2) || install -m 644 $(1) $(2)

install: build
	DESTDIR=$(DESTDIR) cmake --install $(BUILD) --prefix $(PREFIX)
	install -d $(DESTDIR)$(UNITDIR) $(DESTDIR)$(PREFIX)/lib/sysusers.d $(DESTDIR)$(PREFIX)/lib/tmpfiles.d \
	  $(DESTDIR)/etc/udev/rules.d $(DESTDIR)/etc/sysctl.d $(DESTDIR)/etc/default $(DESTDIR)/etc/rigsync \
	  $(DESTDIR)$(PKGLIBDIR)/python $(DESTDIR)$(PREFIX)/bin $(DESTDIR)$(PREFIX)/share/doc/rigsync/examples
	for u in systemd/*.service systemd/*.target; do \
	  $(SUBST) $$u > $(DESTDIR)$(UNITDIR)/$$(basename $$u) && chmod 644 $(DESTDIR)$(UNITDIR)/$$(basename $$u) || exit 1; \
	done
	install -m 644 systemd/rigsync.sysusers $(DESTDIR)$(PREFIX)/lib/sysusers.d/rigsync.conf
	install -m 644 systemd/rigsync.tmpfiles $(DESTDIR)$(PREFIX)/lib/tmpfiles.d/rigsync.conf
	install -m 644 systemd/*.rules $(DESTDIR)/etc/udev/rules.d/
	install -m 644 systemd/rigsync-lcm.conf $(DESTDIR)/etc/sysctl.d/rigsync-lcm.conf
	install -m 755 "$$($(PY) -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')/bin/lcm-logger" $(DESTDIR)$(PKGLIBDIR)/lcm-logger
	install -m 755 systemd/rigsync-lcm-local $(DESTDIR)$(PKGLIBDIR)/rigsync-lcm-local
	rm -rf $(DESTDIR)$(PKGLIBDIR)/python/rigsync
	cd tools && find rigsync -name __pycache__ -prune -o -name _lcmtypes_gen -prune -o -type f \( -name '*.py' -o -name '*.html' \) -print | \
	  while read -r f; do install -D -m 644 "$$f" "$(DESTDIR)$(PKGLIBDIR)/python/$$f" || exit 1; done
	$(SUBST) systemd/rigsync-cli.in > $(DESTDIR)$(PREFIX)/bin/rigsync && chmod 755 $(DESTDIR)$(PREFIX)/bin/rigsync
	# the lcm Python module (its C extension is statically linked) and lcm-spy's jars travel with the package
	site=$$($(PY) -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])'); \
	  rm -rf $(DESTDIR)$(PKGLIBDIR)/python/lcm && install -d $(DESTDIR)$(PKGLIBDIR)/python/lcm && \
	  install -m 644 $$site/lcm/*.py $$site/lcm/_lcm*.so $(DESTDIR)$(PKGLIBDIR)/python/lcm/ && \
	  install -d $(DESTDIR)$(PREFIX)/share/rigsync/java && \
	  install -m 644 $$site/share/java/lcm.jar $$site/share/java/jchart2d-*.jar $$site/share/java/jide-oss-*.jar \
	    $$site/share/java/xmlgraphics-commons-*.jar $(DESTDIR)$(PREFIX)/share/rigsync/java/
	$(SUBST) systemd/rigsync-lcm-spy.in > $(DESTDIR)$(PREFIX)/bin/rigsync-lcm-spy && \
	  chmod 755 $(DESTDIR)$(PREFIX)/bin/rigsync-lcm-spy
	install -m 644 systemd/rigsync.default $(DESTDIR)$(PREFIX)/share/doc/rigsync/examples/default-rigsync
	install -m 644 estimator/rig.example.yaml estimator/tuning.example.yaml \
	  $(DESTDIR)$(PREFIX)/share/doc/rigsync/examples/
	$(call INSTALL_CONF,systemd/rigsync.default,$(DESTDIR)/etc/default/rigsync)
	$(call INSTALL_CONF,estimator/rig.example.yaml,$(DESTDIR)/etc/rigsync/rig.yaml)
	$(call INSTALL_CONF,estimator/tuning.example.yaml,$(DESTDIR)/etc/rigsync/tuning.yaml)

# a Debian package of the same install (PREFIX=/usr): build/deb/rigsync_VERSION_ARCH.deb, checked by lintian
deb: build
	@bash tools/setup/deps-appliance.sh
	bash systemd/deb/build-deb.sh $(BUILD)/deb "$(MAKE)"

# the package installed on a clean Debian 12 root (mmdebstrap, the Debian mirror) and checked there
deb-install-test: deb
	bash systemd/deb/install-test.sh $$(ls -t $(BUILD)/deb/rigsync_*.deb | head -1) $(BUILD)/deb-test

# the package's appliance booted: a Debian 12 disk (the package and a kernel; cached in build/appliance, keyed on
# the package and the test's files) under qemu-system-x86_64 with KVM, simulated sensors on ptys, checks printed
appliance-test: deb
	bash tests/appliance/boot-test.sh $$(ls -t $(BUILD)/deb/rigsync_*.deb | head -1) $(BUILD)/appliance \
	  $(BUILD)/tests/librs_pty_shim.so

FORMAT_BASE ?= HEAD
FORMAT_DIRS := logger estimator firmware tests

lint: deps
	$(VENV)/bin/ruff check --no-cache --config tools/pyproject.toml tools tests
	$(VENV)/bin/ruff check --no-cache --config tools/pyproject.toml --extend-select ANN201 tools/rigsync

# .clang-format describes the C style; the older files are hand-aligned, so only changed lines are formatted
format:
	git clang-format --force $(FORMAT_BASE) -- $(FORMAT_DIRS)

format-check:
	@out=$$(git clang-format --diff $(FORMAT_BASE) -- $(FORMAT_DIRS)); echo "$$out"; \
	  case "$$out" in *"did not modify"*|*"no modified files"*|"") ;; *) exit 1;; esac

clean:
	rm -rf $(BUILD) $(BUILD)-fuzz
