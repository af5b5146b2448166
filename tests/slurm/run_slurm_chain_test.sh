#!/usr/bin/env bash
# Slurm.ShardedChainEqualsOneMachine (tests/CMakeLists.txt, docs/slurm.md): a real Slurm cluster
# of one machine (munged, slurmctld and slurmd on localhost; configuration, key, state and logs
# in a temporary folder) runs scripts/slurm/submit.sh's whole chain, sharded, and the results
# must be one machine's:
#   - the chain's database holds exactly (every table, byte for byte) what one
#     `colmap_boost boost` + `colmap_boost match --verify 1` writes into the same merged database:
#     its matches and two_view_geometries in particular (verification on one thread each);
#   - the chain's mapper registers as many images as one `colmap mapper` on that database;
#   - on examples/scene, the sharded extraction + merge equals one extraction: same image ids,
#     cameras, keypoints and descriptors.
# Cases: examples/scene (5 images, 2 shards, SIFT+Boost-B, exhaustive) and 20 photos of castle-P30
# from ../shared, downscaled into the temporary folder (3 shards, SIFT+Boost-F, 70 listed pairs).
# Usage: run_slurm_chain_test.sh COLMAP_BOOST [SHARED_DIR]. Exit 77 (skipped): not root, or no
# Slurm, munge or COLMAP. The daemons are stopped and the folder removed on any exit.
set -euo pipefail

skip() {
  echo "SKIP: $*"
  exit 77
}
fail() {
  echo "FAIL: $*" >&2
  exit 1
}

[ $# -ge 1 ] || fail "usage: $0 COLMAP_BOOST [SHARED_DIR]"
here=$(cd "$(dirname "$0")" && pwd)
source_dir=$(cd "$here/../.." && pwd)
boost=$(cd "$(dirname "$1")" && pwd)/$(basename "$1")
shared=${2:-$source_dir/../shared}
[ -x "$boost" ] || fail "colmap_boost '$1' is not executable"
[ "$(id -u)" -eq 0 ] || skip "a Slurm cluster of one machine needs root (slurmd runs the jobs)"
for tool in slurmctld slurmd sbatch scontrol squeue sinfo scancel munged; do
  command -v "$tool" > /dev/null || skip "$tool not found (Debian: apt-get install slurm-wlm munge)"
done
colmap=$(command -v "${COLMAP_EXE:-colmap}") || skip "COLMAP not found (colmap or COLMAP_EXE)"
python=""
for p in /usr/bin/python3 python3; do
  if command -v "$p" > /dev/null && "$p" -c 'import sqlite3' 2> /dev/null; then
    python=$(command -v "$p")
    break
  fi
done
[ -n "$python" ] || skip "python3 with sqlite3 not found"
export QT_QPA_PLATFORM=offscreen boost colmap
# How this COLMAP spells use_gpu and num_threads of feature_extractor (docs/colmap.md).
extraction=SiftExtraction
if grep -qE '^COLMAP (3\.(1[3-9]|[2-9][0-9])|[4-9])' <<< "$("$colmap" help 2>&1)"; then
  extraction=FeatureExtraction
fi
start=$SECONDS
# The test fails (and cleans up) by itself before ctest's TIMEOUT (600 s) would kill it.
deadline=$((start + 420))

tmp=$(mktemp -d "${TMPDIR:-/tmp}/fb-slurm-test.XXXXXX")
chmod 755 "$tmp" # munged wants every folder above its socket searchable by all
munged_pid='' ctld_pid='' slurmd_pid='' ref_pid=''

cleanup() {
  local status=$?
  set +e
  if [ -n "$ref_pid" ]; then kill -- "-$ref_pid" 2> /dev/null; wait "$ref_pid" 2> /dev/null; fi
  if [ -n "$ctld_pid" ]; then
    # Cancel what is left, give slurmstepd its moment, then stop both Slurm daemons.
    scancel --quiet --partition fbtest 2> /dev/null
    for _ in $(seq 20); do [ -z "$(squeue -h -o %i 2> /dev/null)" ] && break; sleep 1; done
    scontrol shutdown > /dev/null 2>&1
  fi
  local pid
  for pid in $ctld_pid $slurmd_pid; do
    for _ in $(seq 20); do kill -0 "$pid" 2> /dev/null || break; sleep 0.5; done
    kill "$pid" 2> /dev/null
    wait "$pid" 2> /dev/null
  done
  if [ -n "$munged_pid" ]; then kill "$munged_pid" 2> /dev/null; wait "$munged_pid" 2> /dev/null; fi
  if [ "$status" -ne 0 ] && [ "$status" -ne 77 ]; then
    for f in "$tmp"/log/*.log; do
      [ -f "$f" ] && { echo "== $f (last lines)"; tail -n 15 "$f"; }
    done
  fi
  rm -rf "$tmp"
  exit "$status"
}
trap cleanup EXIT
trap 'exit 143' TERM INT HUP # so that a stopped test stops its daemons too

# --- the cluster ------------------------------------------------------------------------------
mkdir -p "$tmp/munge" "$tmp/state" "$tmp/spool" "$tmp/log"
if command -v mungekey > /dev/null; then
  mungekey --create --keyfile="$tmp/munge/munge.key" --bits=1024
else
  dd if=/dev/urandom of="$tmp/munge/munge.key" bs=128 count=1 status=none
fi
chmod 600 "$tmp/munge/munge.key"
socket=$tmp/munge/munge.socket.2
munged --foreground --socket="$socket" --key-file="$tmp/munge/munge.key" \
  --log-file="$tmp/log/munged.log" --pid-file="$tmp/munge/munged.pid" \
  --seed-file="$tmp/munge/munged.seed" > "$tmp/log/munged.out" 2>&1 &
munged_pid=$!
for _ in $(seq 50); do [ -S "$socket" ] && break; sleep 0.1; done
[ -S "$socket" ] || fail "munged did not start: $(cat "$tmp/log/munged.out")"

read -r ctld_port slurmd_port < <("$python" -c '
import socket
s = [socket.socket() for _ in range(2)]
for x in s: x.bind(("127.0.0.1", 0))
print(*[x.getsockname()[1] for x in s])')
# This machine's CPUs and memory, as slurmd sees them (first line of `slurmd -C`).
node=$(slurmd -C | head -n 1 | sed 's/^NodeName=[^ ]* //')
cat > "$tmp/slurm.conf" << EOF
ClusterName=fbtest
SlurmctldHost=localhost
SlurmctldPort=$ctld_port
SlurmdPort=$slurmd_port
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$socket
StateSaveLocation=$tmp/state
SlurmdSpoolDir=$tmp/spool
SlurmctldPidFile=$tmp/slurmctld.pid
SlurmdPidFile=$tmp/slurmd.pid
SlurmctldLogFile=$tmp/log/slurmctld.log
SlurmdLogFile=$tmp/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerType=sched/builtin
SchedulerParameters=sched_min_interval=100000,batch_sched_delay=0
MpiDefault=none
MailProg=/bin/true
ReturnToService=2
MinJobAge=3600
AccountingStorageType=accounting_storage/none
JobAcctGatherType=jobacct_gather/none
JobCompType=jobcomp/none
NodeName=localhost NodeAddr=127.0.0.1 $node
PartitionName=fbtest Nodes=localhost Default=YES MaxTime=INFINITE State=UP
EOF
export SLURM_CONF=$tmp/slurm.conf
slurmctld -D > "$tmp/log/slurmctld.out" 2>&1 &
ctld_pid=$!
slurmd -D -N localhost > "$tmp/log/slurmd.out" 2>&1 &
slurmd_pid=$!
state=''
for _ in $(seq 60); do
  state=$(sinfo -h -n localhost -o %T 2> /dev/null || true)
  [ "$state" = idle ] && break
  sleep 0.5
done
[ "$state" = idle ] || fail "the node is not idle after 30 s (state '$state')"
echo "cluster up: slurmctld :$ctld_port, slurmd :$slurmd_port, node $node ($((SECONDS - start)) s)"

# --- helpers ----------------------------------------------------------------------------------
# wait_jobs ID...: until every job (every array task) has ended; fails, with its log, on any that
# did not complete.
wait_jobs() {
  local id states
  while :; do
    states=$(for id in "$@"; do scontrol -o show job "$id"; done | grep -o 'JobState=[A-Z_]*' |
      cut -d = -f 2 | sort -u | tr '\n' ' ')
    [[ $states =~ PENDING|RUNNING|CONFIGURING|COMPLETING|SUSPENDED ]] || break
    [ "$SECONDS" -lt "$deadline" ] ||
      fail "jobs $* still not done after $((SECONDS - start)) s: $states"
    sleep 1
  done
  if [ "$states" != "COMPLETED " ]; then
    local line log
    for id in "$@"; do scontrol -o show job "$id"; done | while read -r line; do
      [[ $line =~ JobState=(COMPLETED|CANCELLED) ]] && continue # cancelled: after a failed step
      log=$(grep -o 'StdOut=[^ ]*' <<< "$line" | cut -d = -f 2)
      echo "== $(grep -oE 'JobId=[0-9]+|JobName=[^ ]+|JobState=[A-Z_]+' <<< "$line" | tr '\n' ' ')"
      [ -f "$log" ] && tail -n 20 "$log"
    done
    fail "jobs $* ended as: $states"
  fi
}

# registered SPARSE: the registered images of the largest model in a mapper's output folder.
registered() {
  local best=0 n model
  for model in "$1"/*/; do
    n=$("$colmap" model_analyzer --path "$model" 2>&1 | sed -n 's/.*Registered images: *//p')
    [ "${n:-0}" -gt "$best" ] && best=$n
  done
  echo "$best"
}

# compare_tables A B [extraction]: every table of database A equals B's, row for row, byte for
# byte. With "extraction": but up to 1 in 1000 SIFT descriptors (COLMAP 3.8's CPU SIFT does not
# reproduce every descriptor: keypoint 807 of examples/scene's view2 varies from run to run,
# all zeros in some, whether the images are extracted in one process or in shards).
compare_tables() {
  "$python" - "$@" << 'EOF'
import sqlite3, sys
a, b = (sqlite3.connect(f"file:{p}?mode=ro", uri=True) for p in sys.argv[1:3])
extraction = sys.argv[3:] == ["extraction"]
tables = "SELECT name FROM sqlite_master WHERE type = 'table'"
names = lambda db: sorted(r[0] for r in db.execute(tables))
if names(a) != names(b):
    sys.exit(f"tables differ: {names(a)} / {names(b)}")
varied = total = 0
for t in names(a):
    ra, rb = (db.execute(f'SELECT * FROM "{t}" ORDER BY 1').fetchall() for db in (a, b))
    if extraction and t == "descriptors" and len(ra) == len(rb):
        # By name: COLMAP 4 adds a type column before rows.
        columns = [c[1] for c in a.execute('PRAGMA table_info("descriptors")')]
        rows, cols, data = (columns.index(c) for c in ("rows", "cols", "data"))
        for x, y in zip(ra, rb):
            if [v for k, v in enumerate(x) if k != data] != [v for k, v in enumerate(y) if k != data]:
                sys.exit(f"descriptors of image {x[0]} differ in shape or type")
            w = x[cols]
            total += x[rows]
            varied += sum(x[data][r * w:(r + 1) * w] != y[data][r * w:(r + 1) * w]
                          for r in range(x[rows]))
        if varied * 1000 > total:
            sys.exit(f"{varied} of {total} descriptors differ")
        continue
    if ra != rb:
        diff = sum(x != y for x, y in zip(ra, rb)) + abs(len(ra) - len(rb))
        sys.exit(f"table {t}: {diff} of {max(len(ra), len(rb))} rows differ")
m = a.execute("SELECT COUNT(*), COALESCE(SUM(rows), 0) FROM matches").fetchone()
g = a.execute("SELECT COUNT(*), COALESCE(SUM(rows), 0) FROM two_view_geometries "
              "WHERE rows > 0").fetchone()
n = a.execute("SELECT COUNT(*) FROM two_view_geometries").fetchone()[0]
k = a.execute("SELECT COUNT(*), COALESCE(SUM(rows), 0) FROM keypoints").fetchone()
print(f"  equal, every table ({', '.join(names(a))}): {k[0]} images, {k[1]} keypoints; "
      f"{m[0]} pairs, {m[1]} matches; {n} two-view geometries, {g[0]} with {g[1]} inliers"
      + (f"; {varied} of {total} descriptors differ" if extraction else ""))
EOF
}

# reference WS MODEL IMAGES [PAIRS]: one machine from the chain's merged database: boost, match
# (exhaustive, or the pairs file) + verify on one thread, mapper. Writes WS/../reference.db and
# WS/../reference-sparse.
reference() {
  local ws=$1 ref=$1/../reference.db pairs=()
  [ -z "${4:-}" ] || pairs=(--match_type pairs --match_list_path "$4")
  "$boost" boost --database_path "$ws/merged.db" --output_database_path "$ref" --model "$2" \
    --num_threads 1 > "$ws/../reference.log" 2>&1
  "$boost" match --database_path "$ref" --num_threads 1 --verify 1 --colmap_path "$colmap" \
    "${pairs[@]}" >> "$ws/../reference.log" 2>&1
  mkdir -p "$ws/../reference-sparse"
  "$colmap" mapper --database_path "$ref" --image_path "$3" \
    --output_path "$ws/../reference-sparse" --Mapper.num_threads 1 --Mapper.min_model_size 3 \
    >> "$ws/../reference.log" 2>&1
}

# run_case NAME IMAGES SHARDS MODEL [EXTRACTOR_ARGS [PAIRS_FILE]]: exhaustive matching, or the
# pairs of PAIRS_FILE (--match_type pairs).
run_case() {
  local name=$1 images=$2 shards=$3 model=$4 extractor_args=${5:-} pairs=${6:-} t0=$SECONDS
  ws=$tmp/$name/workspace
  local pair_args=() matching=exhaustive
  if [ -n "$pairs" ]; then
    pair_args=(--match_type pairs --match_list_path "$pairs")
    matching="$(wc -l < "$pairs") listed pairs"
  fi
  echo "== $name: $(find "$images" -type f | wc -l) images, $shards shards, $model, $matching"
  local out
  out=$("$source_dir/scripts/slurm/submit.sh" --image_path "$images" --workspace "$ws" \
    --num_shards "$shards" --model "$model" --partition fbtest --colmap_path "$colmap" \
    --colmap_boost_path "$boost" --cpus_per_task 1 --verify_threads 1 \
    --feature_extractor_args "$extractor_args" "${pair_args[@]}")
  declare -A job
  local step id
  while read -r step id; do job[$step]=$id; done <<< "$out"
  for step in extract merge boost match import mapper; do
    [[ ${job[$step]:-} =~ ^[0-9]+$ ]] || fail "submit.sh printed no $step job id: $out"
  done
  echo "  jobs: $(echo "$out" | tr '\n' ' ')"
  # One machine's run starts from the merged database, beside the chain's later steps.
  wait_jobs "${job[extract]}" "${job[merge]}"
  setsid --wait bash -c "set -euo pipefail; $(declare -f reference); reference \"\$@\"" reference \
    "$ws" "$model" "$images" "$pairs" &
  ref_pid=$!
  wait_jobs "${job[extract]}" "${job[merge]}" "${job[boost]}" "${job[match]}" "${job[import]}" \
    "${job[mapper]}"
  echo "  chain done in $((SECONDS - t0)) s"
  while kill -0 "$ref_pid" 2> /dev/null && [ "$SECONDS" -lt "$deadline" ]; do sleep 1; done
  if kill -0 "$ref_pid" 2> /dev/null; then
    fail "the one-machine run is not done after $((SECONDS - start)) s"
  fi
  wait "$ref_pid" || { tail -n 20 "$ws/../reference.log"; fail "the one-machine run failed"; }
  ref_pid=''
  echo "  (a) chain database == one boost + match --verify 1 (one thread) on the merged database:"
  compare_tables "$ws/database.db" "$ws/../reference.db" || fail "$name: the databases differ"
  local sharded single
  sharded=$(registered "$ws/sparse")
  single=$(registered "$ws/../reference-sparse")
  echo "  (b) registered images: chain $sharded, one machine $single"
  if [ "$sharded" -eq 0 ] || [ "$sharded" != "$single" ]; then
    fail "$name: the chain registered $sharded images, one machine $single"
  fi
  echo "  $name passed in $((SECONDS - t0)) s"
}

# --- case 1: examples/scene, and the sharded extraction against one extraction ----------------
run_case scene "$source_dir/examples/scene" 2 SIFT+Boost-B
one=$tmp/scene/one-extraction.db
"$colmap" feature_extractor --database_path "$one" --image_path "$source_dir/examples/scene" \
  "--$extraction.use_gpu" 0 "--$extraction.num_threads" 1 > "$tmp/scene/one-extraction.log" 2>&1
echo "  (c) sharded extraction + merge == one extraction (ids, cameras, keypoints, descriptors):"
compare_tables "$tmp/scene/workspace/merged.db" "$one" extraction ||
  fail "scene: the merged database is not one extraction's"

# --- case 2: 20 photos of castle-P30, downscaled ----------------------------------------------
castle=$shared/data/multiview-gt/castle-P30/images
if [ ! -d "$castle" ]; then
  echo "castle-P30 case skipped: no $castle (../shared absent)"
elif ! "$python" -c 'import cv2' 2> /dev/null; then
  echo "castle-P30 case skipped: $python has no cv2 (Debian: python3-opencv)"
else
  mkdir -p "$tmp/castle/images"
  "$python" - "$castle" "$tmp/castle/images" << 'EOF'
import cv2, os, sys
src, dst = sys.argv[1:3]
for name in sorted(os.listdir(src))[:20]:
    im = cv2.imread(os.path.join(src, name))
    cv2.imwrite(os.path.join(dst, name), cv2.resize(im, (768, 512), interpolation=cv2.INTER_AREA))
EOF
  # Retrieval-limited matching, as at scale: each photo with the next four (70 pairs).
  pairs=$tmp/castle/pairs.txt
  "$python" - "$tmp/castle/images" "$pairs" << 'EOF'
import os, sys
names = sorted(os.listdir(sys.argv[1]))
with open(sys.argv[2], "w") as f:
    for i, a in enumerate(names):
        for b in names[i + 1:i + 5]:
            f.write(f"{a} {b}\n")
EOF
  run_case castle "$tmp/castle/images" 3 SIFT+Boost-F "--SiftExtraction.max_num_features 1500" \
    "$pairs"
fi
echo "PASSED in $((SECONDS - start)) s"
