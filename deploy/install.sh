#!/usr/bin/env bash
# Installs AME into a project virtual environment, .venv/ at the repository root, on a fresh
# machine (Debian-like, Python >= 3.11). It never installs into the system's Python, so a
# distribution-managed interpreter (PEP 668, EXTERNALLY-MANAGED) works like any other.
#
#   bash deploy/install.sh                    # .venv with the project and its test extra
#   bash deploy/install.sh --extras all       # every optional extra (what CI installs)
#   PYTHON=python3.12 bash deploy/install.sh  # build .venv from another interpreter
#
# Environment: PYTHON (default python3), AME_EXTRAS (comma-separated, default "test"),
# AME_SYSTEM_PACKAGES=0 to leave the Debian packages (Mesa EGL, Chromium) alone.
# Running it again is fast: the project is reinstalled only when pyproject.toml, the extras,
# the interpreter or the repository's place changed. Exit code 2: a Python that cannot be
# used (too old, no venv module) or a bad argument, said in one line.
set -euo pipefail
cd "$(dirname "$0")/.."

say() { echo "install: $*"; }
fail() { echo "install: $*" >&2; exit 2; }

EXTRAS=${AME_EXTRAS-test}
while [ $# -gt 0 ]; do
    case "$1" in
        --extras) [ $# -ge 2 ] || fail "--extras needs a value, e.g. --extras all"
                  EXTRAS=$2; shift 2 ;;
        --extras=*) EXTRAS=${1#--extras=}; shift ;;
        -h|--help) sed -n '2,14p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
        *) fail "unknown argument '$1' (try --help)" ;;
    esac
done
EXTRAS=${EXTRAS// /}
VENV=.venv
VPY=$VENV/bin/python
STAMP=$VENV/.ame-install

# ------------------------------------------------------------------ the interpreter

# Prints "major.minor.micro base_prefix" of an interpreter; the snippet parses on old Pythons too.
py_id() { "$1" -c 'import sys; print("%d.%d.%d %s" % (tuple(sys.version_info[:3]) + (getattr(sys, "base_prefix", sys.prefix),)))' 2>/dev/null; }
new_enough() {  # new_enough "3.11.2 /usr"
    local maj min rest
    IFS=. read -r maj min rest <<< "$1"
    [ "$maj" -gt 3 ] 2>/dev/null || { [ "$maj" -eq 3 ] && [ "$min" -ge 11 ]; } 2>/dev/null
}

reuse=""
if [ -x "$VPY" ] && vid=$(py_id "$VPY") && new_enough "$vid"; then
    if [ -z "${PYTHON:-}" ]; then
        reuse=yes
    elif pid=$(py_id "$PYTHON") && [ "$pid" = "$vid" ]; then
        reuse=yes
    fi
fi

if [ -z "$reuse" ]; then
    PY=${PYTHON:-python3}
    command -v "$PY" >/dev/null 2>&1 ||
        fail "no '$PY' found; install Python >= 3.11 (Debian/Ubuntu: apt install python3 python3-venv) or set PYTHON=/path/to/python3"
    pid=$(py_id "$PY") || fail "'$PY' does not run as a Python interpreter; set PYTHON=/path/to/python3 (>= 3.11)"
    ver=${pid%% *}
    new_enough "$pid" ||
        fail "'$PY' is Python $ver; AME needs Python >= 3.11: install one (Debian 12+, Ubuntu 23.04+: python3; else e.g. pyenv) and run PYTHON=/path/to/python3.11 bash deploy/install.sh"
    mm=${ver%.*}
    "$PY" -c 'import venv, ensurepip' 2>/dev/null ||
        fail "'$PY' (Python $ver) has no venv/ensurepip module; install it (Debian/Ubuntu: apt install python$mm-venv) or set PYTHON= to another Python >= 3.11"
fi
if [ -n "$reuse" ]; then PY=$VPY; fi

# Extras are checked against pyproject.toml so that a misspelt one is an error, not a
# silently smaller install (pip only warns).
"$PY" - "$EXTRAS" <<'EOF' || exit 2
import sys, tomllib
wanted = [e for e in sys.argv[1].split(",") if e]
offered = sorted(tomllib.load(open("pyproject.toml", "rb"))["project"].get("optional-dependencies", {}))
unknown = [e for e in wanted if e not in offered]
if unknown:
    print(f"install: unknown extra {', '.join(unknown)}; pyproject.toml offers {', '.join(offered)}",
          file=sys.stderr)
    sys.exit(2)
EOF

if [ -z "$reuse" ]; then
    if [ -e "$VENV" ]; then
        say "recreating $VENV with $PY (Python $ver); it was made with another or a broken interpreter"
    else
        say "creating $VENV with $PY (Python $ver)"
    fi
    err=$("$PY" -m venv --clear "$VENV" 2>&1 >/dev/null) ||
        fail "'$PY' -m venv $VENV failed (Debian/Ubuntu: apt install python$mm-venv): $(printf '%s' "$err" | tail -n 1)"
    rm -f "$STAMP"
fi

# ------------------------------------------------------------------ the project

target=.; [ -n "$EXTRAS" ] && target=".[$EXTRAS]"
want=$("$VPY" - "$EXTRAS" <<'EOF'
import hashlib, os, sys
h = hashlib.sha256(open("pyproject.toml", "rb").read()).hexdigest()
print(f"pyproject={h} extras={sys.argv[1]} python={sys.version.split()[0]} root={os.getcwd()}")
EOF
)
if [ -f "$STAMP" ] && [ "$(cat "$STAMP")" = "$want" ] && [ -x "$VENV/bin/ame" ]; then
    say "$VENV is up to date (pyproject.toml, extras '${EXTRAS}' unchanged)"
else
    say "installing AME (editable, extras '${EXTRAS}') into $VENV"
    "$VPY" -m pip install --quiet --disable-pip-version-check -e "$target"
    printf '%s\n' "$want" > "$STAMP"
fi

# ------------------------------------------------------------------ Debian packages

# Root (or sudo) is used for these only. Without either, the script says what to install.
as_root() {
    if [ "$(id -u)" -eq 0 ]; then "$@"
    elif command -v sudo >/dev/null 2>&1; then sudo "$@"
    else return 127
    fi
}
apt_install() {  # apt_install WHAT PACKAGE...
    local what=$1; shift
    if ! command -v apt-get >/dev/null 2>&1; then
        say "no apt-get: install $what with your package manager ($*)" >&2
        return 0
    fi
    if [ "$(id -u)" -ne 0 ] && ! command -v sudo >/dev/null 2>&1; then
        say "not root and no sudo: for $what, as root run: apt-get install $*" >&2
        return 0
    fi
    say "adding $* ($what)"
    { as_root apt-get update -qq &&
      as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "$@" >/dev/null; } ||
        say "could not install $* ($what); as root run: apt-get install $*" >&2
}

if [ "${AME_SYSTEM_PACKAGES:-1}" = 0 ]; then
    say "leaving Debian packages alone (AME_SYSTEM_PACKAGES=0)"
else
    # MuJoCo renders headless through EGL (Mesa).
    if ! ldconfig -p 2>/dev/null | grep -q 'libEGL.so.1'; then
        apt_install "headless MuJoCo rendering" libegl1 libegl-mesa0 libgl1-mesa-dri
    fi
    # The console's browser test drives headless Chromium through chromedriver; it skips without.
    if ! { command -v chromium || command -v chromium-browser; } >/dev/null 2>&1 ||
       ! command -v chromedriver >/dev/null 2>&1; then
        apt_install "the console's browser test" chromium chromium-driver
    fi
fi

say "done; run $VENV/bin/ame (or: source $VENV/bin/activate)"
