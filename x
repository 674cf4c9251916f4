#!/usr/bin/env bash
# mimic's entry point.  ./x setup | demo | test | models | fuzz | bench | help
set -euo pipefail
cd "$(dirname "$(readlink -f "$0")")"

# Debian 12 packages the build, the tests, the figures and the benchmarks (stress-ng: the soak) need.
# Rendering: Mesa's EGL and software GL (libegl-dev, libegl-mesa0, libgl1-mesa-dri), ffmpeg for
# the MP4s, xvfb for the live view's test; python3-venv: the throwaway venv that converts the
# hand-tracking models (./x models).
APT_PACKAGES=(libmujoco-dev libmujoco-samples libclang-dev rt-tests stress-ng fonts-dejavu-core pkg-config
    libegl-dev libegl-mesa0 libgl1-mesa-dri ffmpeg xvfb python3-venv)

log() { printf '\033[1m[x]\033[0m %s\n' "$*" >&2; }

packages() {
    local missing=()
    for p in "${APT_PACKAGES[@]}"; do
        dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
    done
    if [ ${#missing[@]} -gt 0 ]; then
        local sudo=""
        [ "$(id -u)" -eq 0 ] || sudo="sudo"
        log "installing Debian packages: ${missing[*]}"
        $sudo apt-get update
        DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y --no-install-recommends "${missing[@]}"
    else
        log "Debian packages present: ${APT_PACKAGES[*]}"
    fi
    if ! command -v cargo >/dev/null; then
        log "cargo not found: install a Rust toolchain >= 1.89 (rustup), then rerun ./x setup"
        exit 1
    fi
}

# The hand-tracking models (MediaPipe Hands, converted to ONNX) into the git-ignored models/:
# pinned wheels, SHA-256 checked, skipped when present (track/provision_models.sh).
models() {
    log "hand-tracking models (track/provision_models.sh)"
    bash track/provision_models.sh
}

setup() {
    packages
    models
    log "building the workspace (release)"
    cargo build --release --workspace --locked
}

demo() {
    setup
    log "main job: the digits demo, headless (figures and report in out/digits/)"
    ./target/release/mimic demo digits --out out/digits
}

tests() {
    packages
    models
    # The `ci` profile (Cargo.toml): optimised code, built without LTO; the integration tests
    # run the binaries built next to them (target/ci/mimicd, target/ci/mimic).
    log "building and running the test suite (profile ci)"
    cargo test --workspace --profile ci --locked
}

fuzz() {
    packages
    # The property tests of every decoder a user's bytes reach (skill JSON, recordings, pose and
    # LASA CSVs, wire messages), with many more cases than `./x test` runs.
    local cases="${FUZZ_CASES:-20000}"
    log "fuzzing the decoders: ${cases} cases per property (FUZZ_CASES to change)"
    PROPTEST_CASES="$cases" cargo test --workspace --profile ci --locked --test 'fuzz_*'
}

bench() {
    setup
    # Each benchmark prints its figures next to a baseline measured in the same run:
    # mj_step vs mujoco-testspeed, loop tick vs mujoco-testspeed, wake-up lateness vs cyclictest,
    # IPC latency vs an in-process iceoryx2 echo, remote (Zenoh) latency vs a Zenoh echo, e-stop
    # latency vs ping, ProMP vs the Python
    # movement_primitives package, the global IK vs the Python mink package; the soak runs a realtime daemon 10 min under stress-ng against a
    # fast-clock reference (MIMIC_SOAK_SECONDS to change).
    cargo bench --workspace --locked
    bash bench/run_promp_compare.sh
    bash bench/run_ik_compare.sh
}

case "${1:-help}" in
    setup) setup ;;
    demo) demo ;;
    test) tests ;;
    models) models ;;
    fuzz) fuzz ;;
    bench) bench ;;
    help | -h | --help)
        sed -n '2p' "$0"
        echo "  setup  install Debian packages (apt-get) and build everything"
        echo "  demo   setup, then the main job (the digits demo, headless)"
        echo "  test   install the Debian packages, then build and run the whole test suite"
        echo "  models fetch and convert the hand-tracking models into models/ (pinned, checked; once)"
        echo "  fuzz   property tests of every decoder with many cases (FUZZ_CASES, default 20000)"
        echo "  bench  setup, then the benchmarks (figures as ratios against baselines)"
        ;;
    *) echo "unknown command '$1'; try ./x help" >&2; exit 2 ;;
esac
