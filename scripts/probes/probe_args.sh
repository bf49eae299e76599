# Argument checks the probe scripts share (sourced, not run): the team size of a shipped student, and the
# `--set key=value` pairs passed on to `train`.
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
