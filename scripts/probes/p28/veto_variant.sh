#!/usr/bin/env bash
# P28 (thirty-seventh session): a variant of the learned veto head for the shipped N-agent MAFC-OA student: P23's
# scripts/probes/p23/veto_variant.sh with the output prefix p28 (docs/results/p28_NAME_fit.{log,json} and
# docs/results/p28_NAME_12obst_<SEED>.{json,md}, 300 episodes at 12 obstacles from seeds 20000, 7100 and 40000).
# Usage: veto_variant.sh NAME N [veto flags...], e.g.
#   veto_variant.sh veto3_perturb 6 --perturb-copies 4 --perturb-near 0.1
PREFIX=p28 exec bash "$(dirname "$0")/../p23/veto_variant.sh" "$@"
