#!/usr/bin/env bash
# Certificates of one multi-host run: a CA, the router's (its names: localhost, 127.0.0.1 and the
# hosts given) and one per identity, the common name being the identity that the router's access
# control reads (config/zenoh/router-secure.json5). Keys never leave the host they are copied to.
#   scripts/make_certs.sh DIR [ROUTER_HOST ...]
set -euo pipefail
dir=${1:?usage: make_certs.sh DIR [ROUTER_HOST ...]}
shift
mkdir -p "$dir"
cd "$dir"
if [ ! -f ca.pem ]; then
  openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -days 365 \
    -subj "/CN=singulate run CA" -keyout ca.key -out ca.pem 2>/dev/null
fi
names="DNS:localhost,IP:127.0.0.1"
for host in "$@"; do
  if [[ $host =~ ^[0-9.]+$ ]]; then names="$names,IP:$host"; else names="$names,DNS:$host"; fi
done
issue() {  # issue NAME SUBJECT_ALT_NAMES
  openssl req -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -subj "/CN=$1" \
    -keyout "$1.key" -out "$1.csr" 2>/dev/null
  printf 'subjectAltName=%s\nbasicConstraints=CA:FALSE\nextendedKeyUsage=serverAuth,clientAuth\n' "$2" > "$1.ext"
  openssl x509 -req -in "$1.csr" -CA ca.pem -CAkey ca.key -CAcreateserial -days 365 \
    -extfile "$1.ext" -out "$1.pem" 2>/dev/null
  rm -f "$1.csr" "$1.ext"
  chmod 600 "$1.key"
}
issue router "$names"
for identity in simrobot perception ranker planner orchestrator labeller operator; do
  issue "$identity" "DNS:$identity"
done
chmod 600 ca.key
echo "certificates in $dir: ca.pem, router and $(ls *.pem | grep -v -e ca.pem -e router.pem | sed 's/.pem//' | tr '\n' ' ')"
