# Helpers the probe scripts share (sourced, not run): checks of the team size of a shipped student and of the
# `--set key=value` pairs passed on to `train`, and the gather scripts' list of DAgger round checkpoints.
check_agents() {  # N
  case $1 in
    3|6) ;;
    *) echo "N must be 3 or 6, not $1" >&2; exit 2 ;;
  esac
}
check_sets() {  # the arguments after SEED
  for arg in "$@"; do
    case $arg in
      --set|*=*) ;;
      *) echo "after SEED only --set key=value pairs, not $arg" >&2; exit 2 ;;
    esac
  done
}
add_rounds() {  # NAME N ROUND...: append NAME=ZIP of P19's DAgger rounds (logs/exp_p19_NAME) to the array `rows`
  local name=$1 n=$2; shift 2
  for k in "$@"; do
    rows+=(p19_${name}_r$k=logs/exp_p19_${name}/mafcoa/obstacles-${n}_1/checkpoints/imitation_round_$k.zip)
  done
}
