#!/usr/bin/env bash
# Make a private CA and the TLS certificates of a swarm deployment (mutual TLS on the Zenoh router).
#
#   deploy/certs/make-certs.sh OUT_DIR NAME [NAME...]
#
# NAME: an IP address or DNS name under which the router is reached (its certificate's
# subjectAltName; clients check it against the host of their `--connect tls/HOST:PORT`).
# Writes into OUT_DIR:
#   ca.pem, ca-key.pem          the CA (keep ca-key.pem off the swarm hosts once you are done)
#   router.pem, router-key.pem  the router's certificate (serverAuth + clientAuth) and key
#   client.pem, client-key.pem  a client certificate (CN "client") for coordinator, env and agents
#                               (also serverAuth, so that a peer, deploy/zenoh/peer.json5, can listen with it)
# More client certificates (one per host, say): CLIENTS="host-a host-b" deploy/certs/make-certs.sh ...
# writes host-a.pem/host-a-key.pem, ...; their CN is the name, usable in `cert_common_names` of
# an access_control subject. Rerunning reuses an existing CA and skips files that already exist,
# so it can add client certificates later. Keys are EC P-256 (PKCS#8), mode 0600.
# Environment: DAYS (validity, default 825), OPENSSL (default openssl), CLIENTS (default "client").
set -euo pipefail
if [ $# -lt 2 ]; then
    echo "usage: $0 OUT_DIR NAME [NAME...]   (NAME: IP or DNS name of the router)" >&2
    exit 2
fi
out=$1
shift
openssl=${OPENSSL:-openssl}
days=${DAYS:-825}
clients=${CLIENTS:-client}

san=""
for name in "$@"; do
    if [[ $name =~ ^[0-9]+(\.[0-9]+){3}$ || $name == *:* ]]; then
        san+="${san:+,}IP:$name"
    else
        san+="${san:+,}DNS:$name"
    fi
done

umask 077
mkdir -p "$out"
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

newkey() {  # newkey FILE: an EC P-256 key, PKCS#8 PEM, mode 0600
    "$openssl" genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1" 2>/dev/null
    chmod 600 "$1"
}

if [ -f "$out/ca.pem" ] && [ -f "$out/ca-key.pem" ]; then
    echo "reusing the CA in $out"
else
    newkey "$out/ca-key.pem"
    "$openssl" req -x509 -new -key "$out/ca-key.pem" -sha256 -days "$days" -subj "/CN=consensus-swarm CA" \
        -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" \
        -addext "subjectKeyIdentifier=hash" -out "$out/ca.pem"
    chmod 644 "$out/ca.pem"
    echo "wrote $out/ca.pem, $out/ca-key.pem"
fi

leaf() {  # leaf NAME CN EXTENDED_KEY_USAGE SUBJECT_ALT_NAME
    local name=$1 cn=$2 eku=$3 alt=$4
    if [ -e "$out/$name.pem" ] || [ -e "$out/$name-key.pem" ]; then
        echo "$out/$name.pem exists; skipped (delete it to make a new one)"
        return
    fi
    newkey "$out/$name-key.pem"
    "$openssl" req -new -key "$out/$name-key.pem" -subj "/CN=$cn" -out "$tmp/$name.csr"
    cat > "$tmp/$name.ext" <<EXT
basicConstraints=critical,CA:FALSE
keyUsage=critical,digitalSignature
extendedKeyUsage=$eku
subjectAltName=$alt
authorityKeyIdentifier=keyid
subjectKeyIdentifier=hash
EXT
    "$openssl" x509 -req -in "$tmp/$name.csr" -CA "$out/ca.pem" -CAkey "$out/ca-key.pem" -CAcreateserial \
        -CAserial "$tmp/ca.srl" -sha256 -days "$days" -extfile "$tmp/$name.ext" -out "$out/$name.pem" 2>/dev/null
    chmod 644 "$out/$name.pem"
    echo "wrote $out/$name.pem, $out/$name-key.pem ($alt)"
}

# The router also gets clientAuth: a router may connect to another router with the same certificate.
leaf router router serverAuth,clientAuth "$san"
for client in $clients; do
    if ! [[ $client =~ ^[A-Za-z0-9._-]+$ ]]; then
        echo "bad client name: $client (letters, digits, . _ -)" >&2
        exit 2
    fi
    leaf "$client" "$client" clientAuth,serverAuth "DNS:$client"
done
