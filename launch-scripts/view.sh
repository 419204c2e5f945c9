# Sourced by the launch scripts (not run): the live view for VIEW=1.
#
# start_view NS LOGS [--use-sim-time]: starts pendulum-foxglove for namespace NS on
# ws://localhost:$VIEW_PORT (8765), its log in LOGS/view.log, adds its pid to `pids`, waits
# until it listens and prints the address. Sets VIEW_SUBS to the number of extra readers of
# the samples it adds (1 with VIEW=1, else 0), for a `--wait-subscribers` count.
# The Foxglove app connects with Open connection -> Foxglove WebSocket; from the desktop only
# outside the test namespace (PENDULUM_NETNS=0 on your own machine).
VIEW_SUBS=0
start_view() {
  [ "${VIEW:-0}" = "1" ] || return 0
  local ns="$1" logs="$2"
  shift 2
  "$BIN/pendulum-foxglove" --ns "$ns" --port "${VIEW_PORT:-8765}" "$@" >"$logs/view.log" 2>&1 &
  local pid=$!
  pids+=($pid)
  VIEW_SUBS=1
  for _ in $(seq 100); do
    grep -q "live view on" "$logs/view.log" 2>/dev/null && break
    kill -0 "$pid" 2>/dev/null || break  # it ended (e.g. the port is taken)
    sleep 0.1
  done
  grep -o "live view on ws://[^,]*" "$logs/view.log" || {
    echo "pendulum-foxglove did not start:"; cat "$logs/view.log"; exit 1
  }
}
