#!/usr/bin/env bash
# The parser property tests of tests/parsers_fuzz.rs at benchmark size: 12 parsers, by default
# 90 000 cases each for the text parsers (FastDepth's graph.json gets a quarter: each case
# loads the weights), about 10^6 in all. Not in the default suite (minutes on 2 cores).
#
#   tools/parser_fuzz.sh [CASES_PER_PARSER] [SEED]
#
# A failure prints the case and seed (rerun with SOL_FUZZ_SEED and the same count) and keeps the
# input that panicked in target/fuzz-failures/.
set -euo pipefail
cd "$(dirname "$0")/.."
export SOL_FUZZ_CASES=${1:-90000} SOL_FUZZ_SEED=${2:-1}
time cargo test --release --workspace --test parsers_fuzz -- --test-threads 2
