#!/usr/bin/env bash
# P26 (thirty-fifth session): a variant of the learned veto head for the shipped N-agent MAFC-OA student: P23's
# scripts/probes/p23/veto_variant.sh with the output prefix p26 (docs/results/p26_NAME_fit.{log,json} and
# docs/results/p26_NAME_12obst_<SEED>.{json,md}, 300 episodes at 12 obstacles from seeds 20000, 7100 and 40000).
# Usage: veto_variant.sh NAME N [veto flags...], e.g.
#   veto_variant.sh veto6_deep10 6 --set 'labels={teammates: reach}' --set inputs=features+neighbours --deep-weight 10
PREFIX=p26 exec bash "$(dirname "$0")/../p23/veto_variant.sh" "$@"
