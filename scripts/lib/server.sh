# Sourced by the scripts that need a running omnid-server (demo.sh).
#
#   omnid_start_server BIN_DIR CONFIG [omnid-server args...]
# starts BIN_DIR/omnid-server with CONFIG on a free loopback port, waits until it serves (printing
# its log and failing if it exits first), stops it when the calling script exits, and sets
# OMNID_PORT, OMNID_SERVER_PID and OMNID_SERVER_LOG.

omnid_free_port() {
  /usr/bin/python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])'
}

omnid_start_server() {
  local bin=$1 config=$2
  shift 2
  OMNID_PORT=$(omnid_free_port)
  OMNID_SERVER_LOG="$(mktemp -t omnid-server.XXXXXX.log)"
  "$bin/omnid-server" --config "$config" --listen "127.0.0.1:$OMNID_PORT" "$@" > "$OMNID_SERVER_LOG" 2>&1 &
  OMNID_SERVER_PID=$!
  trap 'kill -TERM $OMNID_SERVER_PID 2>/dev/null || true; wait $OMNID_SERVER_PID 2>/dev/null || true' EXIT
  for _ in $(seq 600); do
    grep -q "omnid-server: serving" "$OMNID_SERVER_LOG" && return 0
    kill -0 "$OMNID_SERVER_PID" 2>/dev/null || { cat "$OMNID_SERVER_LOG" >&2; return 1; }
    sleep 0.1
  done
  echo "omnid-server did not start serving within 60 s; its log: $OMNID_SERVER_LOG" >&2
  return 1
}
