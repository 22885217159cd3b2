#!/usr/bin/env bash
# Test PKI for the handguide Zenoh deployment (TLS with mutual authentication + access control
# by certificate common name, see docs/DEPLOYMENT.md).
#
#   deploy/pki/gen-certs.sh [OUT_DIR]          (default: deploy/pki/out/, gitignored)
#   deploy/pki/gen-certs.sh --force [OUT_DIR]  regenerate everything, including the CA
#
# Makes, in OUT_DIR:
#   ca.pem, ca.key                 the deployment CA (keep ca.key off the robot)
#   <id>.pem, <id>.key             one identity per machine role, CN = <id>, for
#                                  id in torso base monitor teleop sim
#   rogue/ca.pem, rogue/ca.key     a second, untrusted CA
#   rogue/torso.pem, rogue/torso.key   a "torso" signed by the rogue CA (negative tests)
#
# Every leaf is EC P-256, v3, keyUsage digitalSignature, extendedKeyUsage serverAuth +
# clientAuth (a Zenoh peer both listens and connects), SAN = <id>, <id>.local, localhost,
# 127.0.0.1, ::1 and the test address 10.77.0.N of that role (used only inside network
# namespaces the networked tests create). Add SANs per role with EXTRA_SAN_<id>, e.g.
#   EXTRA_SAN_base="DNS:irl1-base,IP:192.168.50.2" deploy/pki/gen-certs.sh
#
# Validity is short on purpose: DAYS (default 30) for leaves, CA_DAYS (default 60) for CAs.
# Idempotent: an existing file set is kept if it still verifies against the CA, carries the
# requested SANs and stays valid for at least one more day; anything else is (re)made.
set -euo pipefail

umask 077

FORCE=0
if [[ "${1:-}" == "--force" ]]; then
  FORCE=1
  shift
fi
if [[ "${1:-}" == "-h" || "${1:-}" == "--help" ]]; then
  sed -n '2,24p' "$0" | sed 's/^# \{0,1\}//'
  exit 0
fi

SCRIPT_DIR="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
OUT="${1:-$SCRIPT_DIR/out}"
DAYS="${DAYS:-30}"
CA_DAYS="${CA_DAYS:-60}"
IDENTITIES=(torso base monitor teleop sim)

command -v openssl >/dev/null || { echo "gen-certs: openssl not found" >&2; exit 1; }

# Test addresses of the network-namespace topology (tests only, never configured on a host).
test_ip() {
  case "$1" in
    base) echo 10.77.0.1 ;;
    torso) echo 10.77.0.2 ;;
    monitor) echo 10.77.0.3 ;;
    teleop) echo 10.77.0.4 ;;
    sim) echo 10.77.0.5 ;;
    *) echo 10.77.0.254 ;;
  esac
}

san_for() {
  local id="$1" extra_var="EXTRA_SAN_$1"
  local san="DNS:$id,DNS:$id.local,DNS:localhost,IP:127.0.0.1,IP:::1,IP:$(test_ip "$id")"
  if [[ -n "${!extra_var:-}" ]]; then
    san="$san,${!extra_var}"
  fi
  echo "$san"
}

MADE=()
KEPT=()

new_key() { openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1" 2>/dev/null; }

# make_ca DIR CN
make_ca() {
  local dir="$1" cn="$2"
  mkdir -p "$dir"
  if [[ $FORCE == 0 && -s "$dir/ca.pem" && -s "$dir/ca.key" ]] &&
    openssl x509 -in "$dir/ca.pem" -noout -checkend 86400 >/dev/null 2>&1; then
    KEPT+=("$dir/ca.pem")
    return 1 # kept
  fi
  new_key "$dir/ca.key"
  openssl req -x509 -new -key "$dir/ca.key" -sha256 -days "$CA_DAYS" \
    -subj "/O=handguide/CN=$cn" \
    -addext "basicConstraints=critical,CA:TRUE,pathlen:0" \
    -addext "keyUsage=critical,keyCertSign,cRLSign" \
    -addext "subjectKeyIdentifier=hash" \
    -out "$dir/ca.pem" 2>/dev/null
  chmod 644 "$dir/ca.pem"
  MADE+=("$dir/ca.pem (CN=$cn, $CA_DAYS days)")
  return 0 # made
}

# leaf_ok DIR ID SAN: the existing pair is usable
leaf_ok() {
  local dir="$1" id="$2" san="$3" pem="$1/$2.pem" key="$1/$2.key"
  [[ -s "$pem" && -s "$key" ]] || return 1
  openssl verify -CAfile "$dir/ca.pem" "$pem" >/dev/null 2>&1 || return 1
  openssl x509 -in "$pem" -noout -checkend 86400 >/dev/null 2>&1 || return 1
  [[ "$(openssl x509 -in "$pem" -noout -subject -nameopt multiline | sed -n 's/^ *commonName *= *//p')" == "$id" ]] || return 1
  # same public key in cert and key
  [[ "$(openssl x509 -in "$pem" -noout -pubkey)" == "$(openssl pkey -in "$key" -pubout 2>/dev/null)" ]] || return 1
  # every requested SAN present
  local have
  have="$(openssl x509 -in "$pem" -noout -ext subjectAltName 2>/dev/null | tail -n +2 | tr -d ' ')"
  have="${have//IPAddress:/IP:}"
  local want
  IFS=',' read -ra want <<<"$san"
  for w in "${want[@]}"; do
    case "$w" in
      IP:::1) w="IP:0:0:0:0:0:0:0:1" ;;
    esac
    [[ ",$have," == *",$w,"* ]] || return 1
  done
  return 0
}

# make_leaf DIR ID (signed by DIR/ca.*)
make_leaf() {
  local dir="$1" id="$2" san
  san="$(san_for "$id")"
  if [[ $FORCE == 0 ]] && leaf_ok "$dir" "$id" "$san"; then
    KEPT+=("$dir/$id.pem")
    return
  fi
  local tmp
  tmp="$(mktemp -d)"
  new_key "$dir/$id.key"
  openssl req -new -key "$dir/$id.key" -subj "/O=handguide/CN=$id" -out "$tmp/$id.csr" 2>/dev/null
  cat >"$tmp/ext.cnf" <<EOF
basicConstraints=critical,CA:FALSE
keyUsage=critical,digitalSignature
extendedKeyUsage=serverAuth,clientAuth
subjectKeyIdentifier=hash
authorityKeyIdentifier=keyid
subjectAltName=$san
EOF
  openssl x509 -req -in "$tmp/$id.csr" -CA "$dir/ca.pem" -CAkey "$dir/ca.key" \
    -CAcreateserial -CAserial "$tmp/ca.srl" -sha256 -days "$DAYS" \
    -extfile "$tmp/ext.cnf" -out "$dir/$id.pem" 2>/dev/null
  rm -rf "$tmp"
  chmod 644 "$dir/$id.pem"
  chmod 600 "$dir/$id.key"
  MADE+=("$dir/$id.pem + $id.key (CN=$id, $DAYS days, SAN $san)")
}

mkdir -p "$OUT"
OUT="$(cd "$OUT" && pwd)"

# The deployment CA: a new CA invalidates every leaf it signed before.
if make_ca "$OUT" "handguide test CA"; then FORCE_LEAVES=1; else FORCE_LEAVES=0; fi
SAVED_FORCE=$FORCE
[[ $FORCE_LEAVES == 1 ]] && FORCE=1
for id in "${IDENTITIES[@]}"; do
  make_leaf "$OUT" "$id"
done
FORCE=$SAVED_FORCE

# The rogue CA and its "torso", for tests that must be refused.
if make_ca "$OUT/rogue" "handguide ROGUE CA"; then FORCE=1; fi
make_leaf "$OUT/rogue" torso
FORCE=$SAVED_FORCE

echo "gen-certs: PKI in $OUT"
for m in ${MADE[@]+"${MADE[@]}"}; do echo "  made  $m"; done
for k in ${KEPT[@]+"${KEPT[@]}"}; do echo "  kept  $k"; done
echo "gen-certs: distribute ca.pem plus <id>.pem/<id>.key to /etc/handguide/pki/ on each machine;"
echo "           never copy ca.key or rogue/ to a robot."
