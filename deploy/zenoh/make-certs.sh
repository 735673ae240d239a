#!/usr/bin/env bash
# Make the certificates of a TLS-secured run (router-tls.json5 and the
# client-tls-*.json5 configurations): a private CA, the router's server
# certificate and one client certificate per participant, all signed by the
# CA. Needs the openssl command line tool (1.1.1 or 3.x).
#
#   deploy/zenoh/make-certs.sh [--out DIR] [--run RUN] [--router NAME]...
#                              [--client CN]... [--days N] [--force]
#
#   --out DIR      where to write (default: deploy/zenoh/certs, next to this
#                  script; that directory is ignored by git)
#   --run RUN      the run id the client identities are bound to (default:
#                  demo). The client certificates get the common names
#                  coupler.RUN, fluid.RUN and structure.RUN, which are the
#                  subjects of the access control in router-tls.json5.
#   --router NAME  a DNS name or IP address the clients use to reach the
#                  router (repeatable; default: localhost and 127.0.0.1).
#                  Clients check the router's certificate against it.
#   --client CN    also make a client certificate with common name CN, in
#                  CN.crt / CN.key (repeatable)
#   --days N       validity in days (default: 30)
#   --force        overwrite an existing CA in DIR (otherwise refused)
#
# Output (PEM): ca.crt (give to every process), ca.key (the CA's signing
# key: keep it off the run machines), router.crt/router.key (the router
# machine only), coupler.crt/.key, fluid.crt/.key, structure.crt/.key (each
# to its own machine only). Keys are EC P-256, PKCS#8, mode 0600.
# Nothing here is secret until you run it; never commit the output.
set -euo pipefail

here="$(cd "$(dirname "$0")" && pwd)"
out="$here/certs"
run="demo"
days=30
force=0
routers=()
extra=()

usage() { sed -n '2,27p' "$0" | sed 's/^# \{0,1\}//'; }
die() { echo "make-certs.sh: $*" >&2; exit 2; }

while [ $# -gt 0 ]; do
    case "$1" in
        --out) [ $# -ge 2 ] || die "--out needs a directory"; out="$2"; shift 2 ;;
        --run) [ $# -ge 2 ] || die "--run needs a run id"; run="$2"; shift 2 ;;
        --router) [ $# -ge 2 ] || die "--router needs a name"; routers+=("$2"); shift 2 ;;
        --client) [ $# -ge 2 ] || die "--client needs a common name"; extra+=("$2"); shift 2 ;;
        --days) [ $# -ge 2 ] || die "--days needs a number"; days="$2"; shift 2 ;;
        --force) force=1; shift ;;
        -h|--help) usage; exit 0 ;;
        *) die "unknown argument $1 (see --help)" ;;
    esac
done

command -v openssl >/dev/null || die "openssl not found in PATH"
# the run id rules of proto/PROTOCOL.md, section 2
[[ "$run" =~ ^[A-Za-z0-9._-]{1,128}$ ]] || die "invalid run id '$run' (1 to 128 of A-Z a-z 0-9 - _ .)"
[[ "$days" =~ ^[1-9][0-9]*$ ]] || die "--days must be a positive integer, not '$days'"
[ ${#routers[@]} -gt 0 ] || routers=("localhost" "127.0.0.1")
for cn in "${extra[@]+"${extra[@]}"}"; do
    [[ "$cn" =~ ^[A-Za-z0-9._-]{1,64}$ ]] || die "invalid client common name '$cn' (1 to 64 of A-Z a-z 0-9 - _ .)"
    case "$cn" in ca|router|coupler|fluid|structure) die "--client $cn would overwrite $cn.crt/$cn.key" ;; esac
done

mkdir -p "$out"
if [ -e "$out/ca.key" ] && [ "$force" -ne 1 ]; then
    die "$out/ca.key exists; use --force to replace the CA (every certificate must then be remade)"
fi
umask 077
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT

newkey() { openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1" 2>/dev/null; }

# sign NAME CN EXTFILE: NAME.key, NAME.crt signed by the CA
sign() {
    local name="$1" cn="$2" ext="$3"
    newkey "$out/$name.key"
    openssl req -new -key "$out/$name.key" -subj "/CN=$cn" -out "$tmp/$name.csr"
    openssl x509 -req -in "$tmp/$name.csr" -CA "$out/ca.crt" -CAkey "$out/ca.key" \
        -CAcreateserial -CAserial "$tmp/ca.srl" -days "$days" -sha256 \
        -extfile "$ext" -out "$out/$name.crt" 2>/dev/null
}

# the CA
newkey "$out/ca.key"
cat >"$tmp/ca.ext" <<EOF
[req]
distinguished_name = dn
[dn]
[v3_ca]
basicConstraints = critical, CA:TRUE, pathlen:0
keyUsage = critical, keyCertSign, cRLSign
subjectKeyIdentifier = hash
EOF
openssl req -x509 -new -key "$out/ca.key" -subj "/CN=fsi-cosim CA ($run)" -days "$days" \
    -sha256 -config "$tmp/ca.ext" -extensions v3_ca -out "$out/ca.crt"

# the router: a server certificate for every name the clients use
san=""
for r in "${routers[@]}"; do
    if [[ "$r" =~ ^[0-9.]+$ || "$r" == *:* ]]; then san+="IP:$r,"; else san+="DNS:$r,"; fi
done
cat >"$tmp/server.ext" <<EOF
basicConstraints = critical, CA:FALSE
keyUsage = critical, digitalSignature
extendedKeyUsage = serverAuth
subjectAltName = ${san%,}
EOF
sign router "router.$run" "$tmp/server.ext"

# the clients
cat >"$tmp/client.ext" <<EOF
basicConstraints = critical, CA:FALSE
keyUsage = critical, digitalSignature
extendedKeyUsage = clientAuth
EOF
for role in coupler fluid structure; do
    sign "$role" "$role.$run" "$tmp/client.ext"
done
for cn in "${extra[@]+"${extra[@]}"}"; do
    sign "$cn" "$cn" "$tmp/client.ext"
done

chmod 0644 "$out"/*.crt
echo "make-certs.sh: run '$run', router names ${routers[*]}, valid $days days, written to $out:"
(cd "$out" && ls -1 ./*.crt ./*.key | sed 's|^\./|  |')
