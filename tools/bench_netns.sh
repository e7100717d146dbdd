#!/usr/bin/env bash
# The Zenoh rows of `columba bench` across two network namespaces joined by a veth pair (a second
# machine as far as the network goes): the benchmark and its hosts run in one namespace, the
# agents and the raw Zenoh ping-pong peer in the other, so every view, command and ping crosses
# the veth pair. Needs root (ip netns). The addresses (10.231.9.0/30) exist inside the two
# namespaces only; both are removed on exit.
#
#   sudo tools/bench_netns.sh [BIN] [-- BENCH-ARGS...]
#   e.g. tools/bench_netns.sh target/release/columba -- --quick
set -euo pipefail
BIN=${1:-target/release/columba}
shift || true
[ "${1:-}" = "--" ] && shift
BIN=$(readlink -f "$BIN")
[ -x "$BIN" ] || { echo "bench_netns: $BIN is not an executable (cargo build --release)" >&2; exit 2; }
[ "$(id -u)" = 0 ] || { echo "bench_netns: needs root (ip netns)" >&2; exit 2; }
command -v ip > /dev/null || { echo "bench_netns: needs ip (iproute2)" >&2; exit 2; }

BENCH_ARGS=("$@")
TAG=$$
TMPD=$(mktemp -d)
HOST_NS=cbbh-$TAG
AGENT_NS=cbba-$TAG
HOST_ADDR=10.231.9.1
AGENT_ADDR=10.231.9.2
cleanup() {
    rm -rf -- "$TMPD"
    ip netns del "$HOST_NS" 2> /dev/null || true
    ip netns del "$AGENT_NS" 2> /dev/null || true
}
trap cleanup EXIT
ip netns add "$HOST_NS"
ip netns add "$AGENT_NS"
ip link add "vbh$TAG" netns "$HOST_NS" type veth peer name "vba$TAG" netns "$AGENT_NS"
for spec in "$HOST_NS vbh$TAG $HOST_ADDR" "$AGENT_NS vba$TAG $AGENT_ADDR"; do
    set -- $spec
    ip -n "$1" addr add "$3/30" dev "$2"
    ip -n "$1" link set "$2" up
    ip -n "$1" link set lo up
done
echo "bench_netns: host side $HOST_NS ($HOST_ADDR), agent side $AGENT_NS ($AGENT_ADDR)" >&2
ip netns exec "$HOST_NS" "$BIN" bench --transports zenoh --zenoh-listen "$HOST_ADDR" \
    --zenoh-launcher "ip netns exec $AGENT_NS" --plot "$TMPD/ticks.svg" "${BENCH_ARGS[@]}"
