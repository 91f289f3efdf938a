#!/usr/bin/env bash
# Shows that a change kept the pipeline's results: runs the bundled sample with the binary of
# BASE (a git revision) and with the working tree's, and compares every output file byte for
# byte. Exit 0 when every file is identical, 1 otherwise (the differing files are listed).
#
#   scripts/same-outputs.sh BASE [DATASET]      # e.g. scripts/same-outputs.sh origin/main
#
# The outputs carry the crate version in their provenance; with the same version on both sides
# the bytes must be equal. (Across a version bump, compare the tables with a Parquet reader
# instead.) Set CARGO_TARGET_DIR to reuse a build cache. BASE builds in its own folder inside it
# (`same-outputs-base`): the two checkouts have the same crates at different paths, and with one
# folder cargo takes the other checkout's artifacts for fresh (its fingerprints list the other
# paths' files, which did not change).
set -euo pipefail
base=${1:?usage: scripts/same-outputs.sh BASE [DATASET]}
dataset=${2:-datasets/sample}
repo=$(git rev-parse --show-toplevel)
work=$(mktemp -d)
trap 'git -C "$repo" worktree remove --force "$work/base" >/dev/null 2>&1 || true; rm -rf "$work"' EXIT
target=${CARGO_TARGET_DIR:-$repo/target}

git -C "$repo" worktree add --quiet --detach "$work/base" "$base"
echo "building $base ..."
(cd "$work/base" && CARGO_TARGET_DIR=$target/same-outputs-base cargo build --release --locked --quiet)
cp "$target/same-outputs-base/release/emgpipe" "$work/emgpipe-base"
echo "building the working tree ..."
(cd "$repo" && CARGO_TARGET_DIR=$target cargo build --release --locked --quiet)
cp "$target/release/emgpipe" "$work/emgpipe-new"

for side in base new; do
    echo "running $dataset with the $side binary ..."
    (cd "$repo" && "$work/emgpipe-$side" run --dataset "$dataset" --out "$work/out-$side" >"$work/$side.log" 2>&1) || {
        echo "the $side run failed:"; tail -20 "$work/$side.log"; exit 1; }
done

files=$(cd "$work/out-base" && find . -type f ! -name '.merge.lock' | sort)
new_files=$(cd "$work/out-new" && find . -type f ! -name '.merge.lock' | sort)
if [ "$files" != "$new_files" ]; then
    echo "the two runs wrote different sets of files:"
    diff <(echo "$files") <(echo "$new_files") || true
    exit 1
fi
differ=0
while read -r f; do
    cmp -s "$work/out-base/$f" "$work/out-new/$f" || { echo "differs: $f"; differ=$((differ + 1)); }
done <<<"$files"
count=$(echo "$files" | wc -l)
if [ "$differ" -ne 0 ]; then
    echo "$differ of $count files differ"
    exit 1
fi
echo "all $count output files byte-identical ($base vs the working tree, $dataset)"
