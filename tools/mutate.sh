#!/usr/bin/env bash
# Mutation testing of the pure core with mutmut 3 (`make mutate`; not part of `make test`).
#
# mutmut copies the sources into mutants/, rewrites each function of the mutated modules into
# a trampoline over its mutants, puts mutants/ first on sys.path and runs pytest once per
# mutant with MUTANT_UNDER_TEST naming it. The trampoline compares the mutant's module
# (derived from its file path) with the function's __module__, so the file path must read as
# the module name the tests import: `cctm_model/lie/se3.py` for `cctm_model.lie.se3` (and the
# mutants are named after it: `cctm_model.lie.se3.x_se3_log__mutmut_1`). In this repository the
# package sits at src/cctm_model/cctm_model (mutmut would call it `cctm_model.cctm_model.lie.se3`
# and no mutant would ever be switched on) and the tests import the colcon install overlay.
# So the run happens in a scratch workspace, made anew each time:
#   $MUTATE_DIR/cctm_model/  copy of src/cctm_model/cctm_model (mutmut's source_paths)
#   $MUTATE_DIR/tests/       copy of tests/ (mutmut copies it on into mutants/)
#   $MUTATE_DIR/config/      copy of config/ (the tests read <folder above tests/>/config)
#   $MUTATE_DIR/setup.cfg    the [mutmut] section, written from the variables below
# mutants/ comes before the install overlay on sys.path (mutmut puts it there; PYTHONPATH too,
# for subprocesses), so `import cctm_model` is the mutated copy. Before mutmut runs, this
# script checks that; mutmut itself checks that a forced failure in the trampolines fails
# the tests.
#
# Variables:
#   MUTATE_PATHS  modules of cctm_model to mutate, as paths inside the package without .py
#                 (lie/se3, policy/rate_limit; lie.se3 works too) or cctm_sim_driver/<module>
#                 (default: the pure core, the policy classes and the simulated regulator)
#   MUTATE_TESTS  pytest files run against each mutant (globs, relative to the repository)
#   MUTATE_JOBS   mutants tested at once (default 2)
#   MUTATE_DIR    the scratch workspace (default out/mutate; deleted and made anew)
# After the run: every mutant not killed (survived, no tests, timeout, suspicious) that
# docs/mutation.md does not explain on a line "- `<mutant name>`: <why>" is listed with its
# diff and the exit status is 1; all explained or none left: 0.
# The full list of results is in $MUTATE_DIR/results.txt, the diffs of the survivors in
# $MUTATE_DIR/survivors.txt. Run it inside the project environment (tools/run_in_env.sh).
set -euo pipefail

# The whole script is one compound command, so bash has read all of it before it runs any of
# it: editing this file during a run (which takes hours) cannot change the run.
{

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# the default modules and the tests that run against them (the fast tests of the pure core)
CORE="lie/se3 lie/so3 lie/se2 kinematics/muscle config/muscle config/arm config/files config/_fields
      kinematics/backbone arm/single_section arm/base inverse/twist estimation/tag_fit estimation/extrinsic
      estimation/backbone_fit policy/pressure_set policy/setpoint_ramp policy/rate_limit"
CORE_TESTS="tests/test_lie.py tests/test_jacobians.py tests/test_muscle.py tests/test_config.py
            tests/test_backbone.py tests/test_arm.py tests/test_arm_equilibrium.py
            tests/test_fast_paths.py tests/test_input_types.py tests/test_statics.py
            tests/test_inverse_twist.py tests/test_inverse_loaded.py tests/test_inverse_weights.py
            tests/test_inverse_pose.py tests/test_tag_fit.py tests/test_model_sections.py
            tests/test_multi_section_arm.py tests/test_pressure_set.py tests/test_setpoint_ramp.py
            tests/test_rate_limit.py tests/test_regulator.py"
PATHS="${MUTATE_PATHS:-$CORE cctm_sim_driver/regulator}"
TESTS="${MUTATE_TESTS:-$CORE_TESTS}"
JOBS="${MUTATE_JOBS:-2}"
WS="${MUTATE_DIR:-$ROOT/out/mutate}"
PKG="$ROOT/src/cctm_model/cctm_model"
SIM="$ROOT/src/cctm_sim_driver/cctm_sim_driver"
EXPLAINED="$ROOT/docs/mutation.md"

die() { printf 'mutate: %s\n' "$*" >&2; exit 2; }

command -v mutmut >/dev/null || die "mutmut is not installed: run it through tools/run_in_env.sh after make venv"
[[ "$JOBS" =~ ^[1-9][0-9]*$ ]] || die "MUTATE_JOBS must be a positive integer, got '$JOBS'"

only=()
for m in $PATHS; do
    m="${m%.py}"
    [[ "$m" == cctm_sim_driver/* ]] || m="${m//.//}"  # lie.se3 -> lie/se3
    if [[ "$m" == cctm_sim_driver/* ]]; then
        [[ -f "$SIM/${m#cctm_sim_driver/}.py" ]] || die "MUTATE_PATHS: no module ${m#cctm_sim_driver/} in src/cctm_sim_driver/cctm_sim_driver"
        only+=("$m.py")
        continue
    fi
    [[ -f "$PKG/$m.py" ]] || die "MUTATE_PATHS: no module $m in src/cctm_model/cctm_model (give paths like lie/se3, policy/rate_limit, bag/steps, cctm_sim_driver/regulator)"
    only+=("cctm_model/$m.py")
done
[[ ${#only[@]} -gt 0 ]] || die "MUTATE_PATHS is empty"

tests=()
for pattern in $TESTS; do
    for f in $ROOT/$pattern; do
        [[ -f "$f" ]] && tests+=("${f#"$ROOT/"}")
    done
done
[[ ${#tests[@]} -gt 0 ]] || die "MUTATE_TESTS matches no test file: $TESTS"

case "$WS" in
    /|"$ROOT"|"$ROOT/") die "MUTATE_DIR must be a scratch folder of its own, got '$WS'" ;;
esac
rm -rf "$WS"
mkdir -p "$WS"
cp -r "$PKG" "$WS/cctm_model"
cp -r "$SIM" "$WS/cctm_sim_driver"
cp -r "$ROOT/tests" "$WS/tests"
cp -r "$ROOT/config" "$WS/config"
find "$WS" -name __pycache__ -prune -exec rm -rf {} +

{
    echo "[mutmut]"
    echo "source_paths ="
    echo "    cctm_model/"
    echo "    cctm_sim_driver/"
    echo "only_mutate ="
    printf '    %s\n' "${only[@]}"
    echo "also_copy = config/"
    echo "pytest_add_cli_args_test_selection ="
    printf '    %s\n' "${tests[@]}"
    echo "pytest_add_cli_args ="
    echo "    -p"
    echo "    no:cacheprovider"
    # the workspace sits inside this repository's git tree, but is not what git tracks
    echo "use_git_change_detection = false"
} > "$WS/setup.cfg"

echo "mutate: mutating ${only[*]}"
echo "mutate: against ${tests[*]}"
echo "mutate: workspace $WS, $JOBS at once"

cd "$WS"
export PYTHONPATH="$WS/mutants${PYTHONPATH:+:$PYTHONPATH}"

# mutmut re-selects each mutant's tests by node id; pytest escapes non-ASCII ids ('m\xfc'),
# and an escaped id is not found again on a command line: that mutant's run would end
# "suspicious" (pytest's usage error), untested. Refuse such ids up front.
odd="$(cd tests/.. && python -m pytest --collect-only -q -p no:cacheprovider "${tests[@]}" 2>/dev/null | LC_ALL=C grep -E '::' | LC_ALL=C grep -E '\\|[^ -~]' || true)"
[[ -z "$odd" ]] || die "test ids mutmut cannot select again (non-ASCII or backslash; give the parametrization ASCII ids):
$odd"

# The copy that the tests will import must be the workspace's, not the install overlay's.
mkdir -p mutants
for pkg in cctm_model cctm_sim_driver; do
    cp -r "$pkg" "mutants/$pkg"
    where="$(cd tests && python -c "import $pkg; print($pkg.__file__)")"
    [[ "$where" == "$WS/mutants/$pkg/__init__.py" ]] || die "tests would import $pkg from $where, not from $WS/mutants"
done
# Keep the (now empty) mutants/: a folder on PYTHONPATH that did not exist when the
# interpreter started is never looked in again (importlib caches it as no finder).
rm -rf mutants/cctm_model mutants/cctm_sim_driver

mutmut run --max-children "$JOBS"

mutmut results --all true > results.txt
awk -F': ' '$2 != "killed" && $2 != "" {gsub(/^ +/, "", $1); print $1 "\t" $2}' results.txt > not_killed.tsv
killed="$(grep -c ': killed$' results.txt || true)"
total="$(grep -c ': ' results.txt || true)"
[[ "$killed" -gt 0 ]] || die "no mutant was killed out of $total: the tests did not run against the mutants"

: > survivors.txt
unexplained=0
while IFS=$'\t' read -r name status; do
    { echo "=== $name ($status)"; mutmut show "$name"; echo; } >> survivors.txt
    if ! grep -qF -- "- \`$name\`:" "$EXPLAINED" 2>/dev/null; then
        unexplained=$((unexplained + 1))
        echo "mutate: not killed and not explained in docs/mutation.md: $name ($status)"
        mutmut show "$name"
    fi
done < not_killed.tsv

# An explanation of a mutant this run killed is stale (a test now catches it): say so.
grep -o -- '^- `cctm_\(model\|sim_driver\)\.[^`]*`:' "$EXPLAINED" 2>/dev/null | sed 's/^- `//; s/`:$//' | while read -r name; do
    if grep -qxF -- "    $name: killed" results.txt; then
        echo "mutate: docs/mutation.md explains $name, which this run killed: drop its line"
    fi
done

echo "mutate: $killed of $total mutants killed, $(wc -l < not_killed.tsv) not killed, $unexplained of them unexplained"
echo "mutate: results in $WS/results.txt, diffs of the survivors in $WS/survivors.txt"
[[ "$unexplained" -eq 0 ]]
exit
}
