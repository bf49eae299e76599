#!/usr/bin/env bash
# P29 (thirty-eighth session): a variant of the learned veto head for the shipped N-agent MAFC-OA student: P23's
# scripts/probes/p23/veto_variant.sh with the output prefix p29 (docs/results/p29_NAME_fit.{log,json} and
# docs/results/p29_NAME_12obst_<SEED>.{json,md}, 300 episodes at 12 obstacles from seeds 20000, 7100 and 40000).
# Usage: veto_variant.sh NAME N [veto flags...], e.g. (a head fitted with its contact part acting in rounds 1-2)
#   veto_variant.sh veto3_contact 3 --set contact=true
PREFIX=p29 exec bash "$(dirname "$0")/../p23/veto_variant.sh" "$@"
