# shellcheck shell=bash
# Shared by the scripts of scripts/slurm (sourced, not run): options, checks, temporary files.
# A batch job runs a copy of its script from Slurm's spool folder, so the step scripts find this
# file through FB_SLURM_DIR, which submit.sh exports to every job.

# A COLMAP without a display (compute nodes) needs Qt's offscreen platform.
export QT_QPA_PLATFORM="${QT_QPA_PLATFORM:-offscreen}"

fb_name=$(basename "$0")
# In a batch job $0 is Slurm's copy ("slurm_script"): name the step by its job name instead.
[ -n "${SLURM_JOB_NAME:-}" ] && [ "$fb_name" = slurm_script ] && fb_name=$SLURM_JOB_NAME

die() {
  echo "$fb_name: error: $*" >&2
  exit 2
}

# parse_options NAME... -- ARG...: each "--NAME VALUE" of the arguments sets opt_NAME; anything
# else is refused. Defaults are whatever opt_NAME held before.
parse_options() {
  local names=()
  while [ $# -gt 0 ] && [ "$1" != -- ]; do names+=("$1"); shift; done
  shift
  while [ $# -gt 0 ]; do
    local key=${1#--} known=0 n
    for n in "${names[@]}"; do [ "--$n" = "$1" ] && known=1; done
    [ "$known" = 1 ] || die "unknown option '$1' (options: ${names[*]/#/--})"
    [ $# -ge 2 ] || die "option '$1' needs a value"
    printf -v "opt_$key" '%s' "$2"
    shift 2
  done
}

# require NAME...: each --NAME was given (non-empty).
require() {
  local n v
  for n in "$@"; do
    v="opt_$n"
    [ -n "${!v:-}" ] || die "missing --$n"
  done
}

# need_tool WHAT PATH: PATH (a name on PATH, or a file) can be run; prints its full path.
need_tool() {
  command -v "$2" 2> /dev/null || die "$1 '$2' not found or not executable (on $HOSTNAME)"
}

# The shard of an array task: --shard_index if given, else SLURM_ARRAY_TASK_ID.
shard_index() {
  local i=${opt_shard_index:-${SLURM_ARRAY_TASK_ID:-}}
  [[ $i =~ ^[0-9]+$ ]] || die "no shard index: run as a job array task or pass --shard_index"
  echo "$i"
}

# Threads for one step: the CPUs Slurm gave the job, else every core of this machine.
job_threads() { echo "${SLURM_CPUS_PER_TASK:-$(nproc)}"; }

# temp_beside VAR PATH: sets VAR to a fresh temporary name next to PATH (same file system, so
# `mv` is atomic), removed when the script exits unless it was moved into place by then.
fb_temps=()
temp_beside() {
  local t
  t="$2.tmp-${HOSTNAME%%.*}-$$-${#fb_temps[@]}"
  rm -rf "$t"
  fb_temps+=("$t")
  printf -v "$1" '%s' "$t"
}
remove_temps() { [ ${#fb_temps[@]} -eq 0 ] || rm -rf "${fb_temps[@]}"; }
trap remove_temps EXIT
# scancel and time limits send SIGTERM: exit through the EXIT trap rather than past it.
trap 'exit 143' TERM INT HUP

# extraction_prefix COLMAP: how that COLMAP spells use_gpu and num_threads of feature_extractor
# (SiftExtraction.* to 3.12, FeatureExtraction.* from 3.13; docs/colmap.md).
extraction_prefix() {
  local major=0 minor=0
  read -r major minor < <("$1" help 2>&1 | sed -n 's/^COLMAP \([0-9]*\)\.\([0-9]*\).*/\1 \2/p' |
    head -n 1) || true
  if [ "${major:-0}" -gt 3 ] || { [ "${major:-0}" -eq 3 ] && [ "${minor:-0}" -ge 13 ]; }; then
    echo FeatureExtraction
  else
    echo SiftExtraction
  fi
}
