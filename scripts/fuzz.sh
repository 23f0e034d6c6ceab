#!/usr/bin/env bash
# Bounded libFuzzer run of the readers (PLY, OBJ, markers, session.json); a separate CI job, not part of
# scripts/test.sh. Builds the targets of tests/fuzz with clang, ASan and UBSan into build-fuzz, makes a seed
# corpus from datasets/ict-demo (scans and the template cut down to a few hundred vertices), runs each target
# for FUZZ_SECONDS (default 60) and exits non-zero if any target found a crash, a leak, a hang or a
# sanitizer report. Crash inputs land in build-fuzz/fuzz-artifacts/<target>/.
#   FUZZ_SECONDS=600 scripts/fuzz.sh            longer runs
#   FUZZ_TARGETS="ply obj" scripts/fuzz.sh      some targets only
#   FUZZ_PARALLEL=1 scripts/fuzz.sh             all targets at once (a process each)
#   FUZZ_TIMEOUT=300 nice -n 19 scripts/fuzz.sh  in the background (a starved input is not a hang)
#   SUPERPOSE_FUZZ_BUILD_DIR=...  FUZZ_JOBS=N   build folder, build parallelism
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build="${SUPERPOSE_FUZZ_BUILD_DIR:-$root/build-fuzz}"
secs="${FUZZ_SECONDS:-60}"
# Wall-clock seconds one input may take before it counts as a hang. Raise it when the fuzzers run
# at low priority beside other work: a starved process trips a short timeout without any hang.
input_timeout="${FUZZ_TIMEOUT:-10}"
targets="${FUZZ_TARGETS:-ply obj markers session}"
jobs="${FUZZ_JOBS:-$(nproc)}"

# Debian's clang and its libFuzzer runtime.
have_fuzzer_rt() { compgen -G "/usr/lib/llvm-*/lib/clang/*/lib/linux/libclang_rt.fuzzer-x86_64.a" >/dev/null; }
if ! command -v clang++ >/dev/null || ! have_fuzzer_rt; then
  sudo=()
  [ "$(id -u)" -ne 0 ] && sudo=(sudo)
  "${sudo[@]}" apt-get install -y clang libclang-rt-14-dev
fi

if [ ! -f "$build/CMakeCache.txt" ]; then
  cmake -S "$root" -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_CXX_COMPILER=clang++ \
    -DSUPERPOSE_FUZZ=ON -DSUPERPOSE_BUILD_TESTS=OFF
fi
bins=()
for t in $targets; do bins+=("fuzz_$t"); done
ninja -C "$build" -j "$jobs" "${bins[@]}"

# Seeds: small but real inputs of every format the readers take.
seeds="$build/fuzz-seeds"
rm -rf "$seeds"
mkdir -p "$seeds"/{ply,obj,markers,session}
python3 - "$root/datasets/ict-demo" "$seeds" <<'PY'
import json, os, struct, sys
demo, out = sys.argv[1], sys.argv[2]

def read_binary_ply(path):
    b = open(path, 'rb').read()
    end = b.index(b'end_header\n') + len(b'end_header\n')
    header = b[:end].decode().splitlines()
    nv = int(next(l for l in header if l.startswith('element vertex')).split()[2])
    nf = int(next(l for l in header if l.startswith('element face')).split()[2])
    assert 'property float z' in header and 'property list uchar int vertex_indices' in header
    v = [struct.unpack_from('<3f', b, end + 12 * i) for i in range(nv)]
    p, f = end + 12 * nv, []
    for _ in range(nf):
        n = b[p]
        f.append(struct.unpack_from('<%di' % n, b, p + 1))
        p += 1 + 4 * n
    return v, f

def cut(v, f, n):
    """The first n vertices and the faces that use only them."""
    return v[:n], [t for t in f if max(t) < n]

def ply(v, f, fmt):
    h = 'ply\nformat %s 1.0\ncomment seed\nelement vertex %d\nproperty float x\nproperty float y\nproperty float z\n' \
        'element face %d\nproperty list uchar int vertex_indices\nend_header\n' % (fmt, len(v), len(f))
    if fmt == 'ascii':
        return (h + ''.join('%g %g %g\n' % p for p in v) + ''.join('%d %s\n' % (len(t), ' '.join(map(str, t))) for t in f)).encode()
    e = '<' if fmt == 'binary_little_endian' else '>'
    body = b''.join(struct.pack(e + '3f', *p) for p in v)
    body += b''.join(struct.pack(e + 'B%di' % len(t), len(t), *t) for t in f)
    return h.encode() + body

def write(sub, name, data):
    with open(os.path.join(out, sub, name), 'wb') as fh:
        fh.write(data if isinstance(data, bytes) else data.encode())

v, f = read_binary_ply(os.path.join(demo, 'scans', 'neutral.ply'))
for n in (12, 60, 200):
    cv, cf = cut(v, f, n)
    for fmt in ('ascii', 'binary_little_endian', 'binary_big_endian'):
        write('ply', 'neutral_%d_%s.ply' % (n, fmt), ply(cv, cf, fmt))
# Extra properties and a quad, as other scanners write them.
write('ply', 'extras.ply', 'ply\nformat ascii 1.0\nelement vertex 4\nproperty double x\nproperty double y\nproperty double z\n'
      'property uchar red\nproperty float nx\nelement face 1\nproperty list uint8 uint32 vertex_indices\nproperty int flags\n'
      'end_header\n0 0 0 255 1\n1 0 0 0 1\n1 1 0 3 1\n0 1 0 9 1\n4 0 1 2 3 7\n')

lines = open(os.path.join(demo, 'template.obj')).read().splitlines()
tv = [l for l in lines if l.startswith('v ')]
tf = [l for l in lines if l.startswith('f ')]
for n in (20, 150):
    faces = [l for l in tf if max(int(x) for x in l.split()[1:]) <= n]
    write('obj', 'template_%d.obj' % n, '\n'.join(lines[:2] + tv[:n] + faces) + '\n')
write('obj', 'forms.obj', 'o quad\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvn 0 0 1\n'
      'g a\nusemtl m\nf 1/1/1 2/2/1 3/3/1 4/4/1\nf -4//1 -3//1 -2//1\nf 1/1 3/3 4/4\ns off\n')

scans = sorted(x for x in os.listdir(os.path.join(demo, 'scans')) if x.endswith('.markers.json'))
for x in scans[:6] + ['neutral.markers.json']:
    write('markers', x, open(os.path.join(demo, 'scans', x), 'rb').read())
write('markers', 'template.markers.json', open(os.path.join(demo, 'template.markers.json'), 'rb').read())

s = json.load(open(os.path.join(demo, 'session.json')))
write('session', 'session.json', json.dumps(s, indent=1))
small = dict(s)
small['scans'] = s['scans'][:3]
small['shapes'] = s['shapes'][:4]
write('session', 'small.json', json.dumps(small))
PY

mkdir -p "$build/fuzz-corpus" "$build/fuzz-artifacts" "$build/fuzz-logs"
status=0
summary="$build/fuzz-logs/summary.txt"
: >"$summary"
run_target() {
  local t="$1" corpus artifacts log max_len rc start took execs found line
  corpus="$build/fuzz-corpus/$t"
  artifacts="$build/fuzz-artifacts/$t"
  log="$build/fuzz-logs/$t.log"
  rm -rf "$artifacts"  # this run's findings only
  mkdir -p "$corpus" "$artifacts"
  max_len=65536
  [ "$t" = markers ] && max_len=8192
  echo "fuzz_$t: ${secs} s ..." >&2
  rc=0
  start=$(date +%s)
  # -timeout: an input that takes FUZZ_TIMEOUT s is reported as a hang; -rss_limit_mb: a reader that allocates
  # what the data cannot hold is reported as out of memory.
  "$build/tests/fuzz/fuzz_$t" -max_total_time="$secs" -max_len="$max_len" -timeout="$input_timeout" -rss_limit_mb=2048 \
    -print_final_stats=1 -artifact_prefix="$artifacts/" "$corpus" "$seeds/$t" >"$log" 2>&1 || rc=$?
  took=$(( $(date +%s) - start ))
  execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)
  # Crashes, leaks, hangs and out-of-memory inputs are findings; a "slow unit" (an input that took
  # over 10 s of wall time) is a hint, and under load it is usually the process being starved: each
  # is run again on its own and its time is reported, and only one that is slow again is a finding.
  found=$(find "$artifacts" -type f ! -name 'slow-unit-*' | wc -l)
  local slow="" s0 s1 dt
  for f in $(find "$artifacts" -type f -name 'slow-unit-*' | sort); do
    s0=$(date +%s.%N)
    "$build/tests/fuzz/fuzz_$t" -timeout="$input_timeout" "$f" >/dev/null 2>&1 || found=$((found + 1))
    s1=$(date +%s.%N)
    dt=$(awk -v a="$s0" -v b="$s1" 'BEGIN { printf "%.2f", b - a }')
    slow="$slow $(basename "$f") again in ${dt} s;"
    awk -v d="$dt" 'BEGIN { exit !(d > 10) }' && found=$((found + 1))
  done
  line="fuzz_$t: ${execs:-?} executions in ${took} s, corpus $(find "$corpus" -type f | wc -l) inputs, exit $rc, $found finding(s)${slow:+, slow units:$slow}"
  echo "$line" | tee -a "$summary" >&2
  if [ "$rc" -ne 0 ] || [ "$found" -ne 0 ]; then
    grep -m5 -E "ERROR|runtime error|fuzz:|deadly signal|Test unit written" "$log" >&2 || true
    return 1
  fi
}
# FUZZ_PARALLEL=1 runs the targets at the same time (one process each), else one after the other.
pids=()
for t in $targets; do
  if [ "${FUZZ_PARALLEL:-0}" = 1 ]; then
    run_target "$t" &
    pids+=("$!")
  else
    run_target "$t" || status=1
  fi
done
for p in "${pids[@]}"; do
  wait "$p" || status=1
done
echo "summary in $summary" >&2
exit "$status"
