#!/usr/bin/env bash
# Generates throw-away TLS material for the TLS/mTLS tests into DIR (nothing is committed):
#   ca.pem/ca.key           the test CA
#   server.pem/server.key   server certificate for 127.0.0.1 and localhost, signed by the CA
#   client.pem/client.key   client certificate (clientAuth), signed by the CA
#   rogue-ca.pem, rogue-client.pem/.key   a second CA and a client certificate it signed
#                                         (must be refused by a server trusting only ca.pem)
# EC P-256 keys, valid for 2 days. Needs the openssl CLI (scripts/setup --profile test).
#   tests/data/tls/make_test_certs.sh DIR
set -euo pipefail
dir="${1:?usage: make_test_certs.sh DIR}"
mkdir -p "$dir"
cd "$dir"

ca() {  # NAME CN
  cat > "$1.cnf" <<CNF
[req]
distinguished_name = dn
prompt = no
x509_extensions = v3_ca
[dn]
CN = $2
[v3_ca]
basicConstraints = critical,CA:TRUE
keyUsage = critical,keyCertSign,cRLSign
subjectKeyIdentifier = hash
CNF
  openssl req -x509 -config "$1.cnf" -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes \
    -keyout "$1.key" -out "$1.pem" -days 2 2>/dev/null
}

leaf() {  # NAME CA CN SERIAL EXTENSIONS...
  local name="$1" ca="$2" cn="$3" serial="$4"
  shift 4
  printf '%s\n' "basicConstraints = CA:FALSE" "keyUsage = critical,digitalSignature" \
    "authorityKeyIdentifier = keyid" "$@" > "$name.ext"
  openssl req -new -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes \
    -keyout "$name.key" -out "$name.csr" -subj "/CN=$cn" 2>/dev/null
  openssl x509 -req -in "$name.csr" -CA "$ca.pem" -CAkey "$ca.key" -set_serial "$serial" \
    -days 2 -out "$name.pem" -extfile "$name.ext" 2>/dev/null
}

ca ca "accelpos test CA"
ca rogue-ca "accelpos rogue CA"
leaf server ca localhost 2 "extendedKeyUsage = serverAuth" \
  "subjectAltName = IP:127.0.0.1,DNS:localhost"
leaf client ca "gateway test client" 3 "extendedKeyUsage = clientAuth"
leaf rogue-client rogue-ca "rogue client" 4 "extendedKeyUsage = clientAuth"
openssl verify -CAfile ca.pem server.pem client.pem >/dev/null
