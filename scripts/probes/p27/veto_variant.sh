#!/usr/bin/env bash
# P27 (thirty-sixth session): a variant of the learned veto head for the shipped N-agent MAFC-OA student: P23's
# scripts/probes/p23/veto_variant.sh with the output prefix p27 (docs/results/p27_NAME_fit.{log,json} and
# docs/results/p27_NAME_12obst_<SEED>.{json,md}, 300 episodes at 12 obstacles from seeds 20000, 7100 and 40000).
# Usage: veto_variant.sh NAME N [veto flags...], e.g.
#   veto_variant.sh veto6_depths 6 --set 'labels={teammates: reach}' --set inputs=features+neighbours --set depths=true
PREFIX=p27 exec bash "$(dirname "$0")/../p23/veto_variant.sh" "$@"
