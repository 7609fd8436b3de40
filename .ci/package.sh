# shellcheck shell=bash
# Packaging check (issue 23, step 6), sourced by .ci/run: `. .ci/package.sh; package_check python3`.
#
# package_check PYTHON [OUT]
#   Builds the sdist and the wheel with `python -m build` (in an isolated build environment,
#   from a copy of the tree: nothing is written into it), checks that the sdist carries the
#   package data the default scene needs (arap_gle/scene/data: the scenes, the knight mesh and
#   its selection), installs the wheel into a fresh virtual environment and runs
#   `arap-gle --quiet run --frames 2` there from an empty folder; then the same from the
#   sdist (pip builds it). OUT (default: a new temporary folder) keeps the dist/ files.
#   Returns non-zero, with a `ci: package: ...` line, at the first thing that fails.
package_check() {
  local py="$1" out="${2:-}" root tools src dist sdist wheel kind venv work
  root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
  [ -n "$out" ] || out="$(mktemp -d)"
  dist="$out/dist"
  mkdir -p "$dist"

  # the build front end in its own environment (the project's venv need not have it)
  tools="$(mktemp -d)/build-tools"
  "$py" -m venv "$tools" || { echo "ci: package: no venv for $py"; return 1; }
  "$tools/bin/python" -m pip install --quiet --upgrade pip build \
    || { echo "ci: package: could not install the 'build' front end"; return 1; }

  # build from the files git tracks (what a clone has), not from a working tree's leftovers
  src="$(mktemp -d)/src"
  mkdir -p "$src"
  (cd "$root" && git ls-files -z --cached --others --exclude-standard \
     | while IFS= read -r -d '' f; do [ ! -e "$f" ] || cp --parents -- "$f" "$src/" || exit 1; done) \
    || { echo "ci: package: could not copy the tree"; return 1; }
  (cd "$src" && "$tools/bin/python" -m build --outdir "$dist" . >"$out/build.log" 2>&1) \
    || { tail -20 "$out/build.log"; echo "ci: package: python -m build failed"; return 1; }
  sdist="$(ls "$dist"/arap_gle-*.tar.gz 2>/dev/null | head -1)"
  wheel="$(ls "$dist"/arap_gle-*.whl 2>/dev/null | head -1)"
  [ -n "$sdist" ] && [ -n "$wheel" ] || { echo "ci: package: no sdist or no wheel in $dist"; return 1; }

  # the package data both must carry: every shipped scene, the knight and its selection
  local need f listing
  need="$(cd "$root" && git ls-files arap_gle/scene/data | grep -v '\.py$')"
  listing="$(tar -tzf "$sdist")"
  for f in $need; do
    grep -qx "arap_gle-[^/]*/$f" <<<"$listing" || { echo "ci: package: the sdist lacks $f"; return 1; }
  done
  listing="$("$tools/bin/python" -m zipfile -l "$wheel")"
  for f in $need; do
    grep -q "^$f " <<<"$listing" || { echo "ci: package: the wheel lacks $f"; return 1; }
  done

  # each installed into a fresh environment runs the default scene from an empty folder
  for kind in wheel sdist; do
    venv="$(mktemp -d)/venv"; work="$(mktemp -d)"
    "$py" -m venv "$venv"
    "$venv/bin/python" -m pip install --quiet --upgrade pip
    if [ "$kind" = wheel ]; then f="$wheel"; else f="$sdist"; fi
    "$venv/bin/python" -m pip install --quiet "$f" \
      || { echo "ci: package: pip could not install the $kind"; return 1; }
    (cd "$work" && "$venv/bin/arap-gle" --quiet run --frames 2 >"$out/run-$kind.log" 2>&1) \
      || { tail -20 "$out/run-$kind.log"; echo "ci: package: arap-gle run failed from the $kind"; return 1; }
    test -f "$work/knight_out/frame_0001.off" && test -f "$work/knight_out/report.json" \
      || { echo "ci: package: the $kind's run wrote no frames"; return 1; }
    echo "ci: package: the $kind ($(basename "$f")) installed with $("$venv/bin/python" --version) ran the default scene"
  done
}
