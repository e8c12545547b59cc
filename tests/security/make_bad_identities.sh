#!/usr/bin/env bash
# Identities the live security tests expect the server to refuse, made from a keystore of
# scripts/dds-security-keys (KEYS) into OUT:
#   OUT/foreign/      a whole second keystore (its own CAs) with the same names: robotA, ops
#   OUT/expired/      robotB's key with a certificate from the REAL identity CA that has expired
#   OUT/rogue/        robotB's real identity with permissions granting insightmap/reply/*, signed
#                     by a rogue permissions CA (which this folder also names as its permissions CA)
set -euo pipefail
KEYS=$1
OUT=$2
HERE=$(cd "$(dirname "$0")" && pwd)
mkdir -p "$OUT"
"$HERE/../../scripts/dds-security-keys" "$OUT/foreign" --robots robotA --admin ops >/dev/null

rm -rf "$OUT/expired" && cp -r "$KEYS/robotB" "$OUT/expired"
openssl req -new -key "$OUT/expired/key.pem" -subj "/O=InsightMap/CN=robotB" -out "$OUT/expired/cert.csr" 2>/dev/null
# -days -1: notAfter one day before notBefore (now), i.e. expired since yesterday.
openssl x509 -req -in "$OUT/expired/cert.csr" -CA "$KEYS/ca/identity_ca.cert.pem" -CAkey "$KEYS/ca/identity_ca.key.pem" \
  -set_serial 0x$(openssl rand -hex 16) -days -1 -sha256 -out "$OUT/expired/cert.pem" 2>/dev/null
rm "$OUT/expired/cert.csr"

rm -rf "$OUT/rogue" && cp -r "$KEYS/robotB" "$OUT/rogue"
openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$OUT/rogue/rogue_ca.key.pem"
openssl req -x509 -new -key "$OUT/rogue/rogue_ca.key.pem" -sha256 -days 30 -subj "/O=InsightMap/CN=Rogue CA" \
  -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,digitalSignature" \
  -out "$OUT/rogue/permissions_ca.cert.pem" 2>/dev/null
sed -e 's#<topic>insightmap/reply/robotB</topic>#<topic>insightmap/reply/*</topic>#' "$KEYS/robotB/permissions.xml" \
  >"$OUT/rogue/permissions.xml"
grep -q 'insightmap/reply/\*' "$OUT/rogue/permissions.xml"
openssl smime -sign -text -in "$OUT/rogue/permissions.xml" -out "$OUT/rogue/permissions.p7s" \
  -signer "$OUT/rogue/permissions_ca.cert.pem" -inkey "$OUT/rogue/rogue_ca.key.pem"
# Its governance must verify under its own (rogue) permissions CA too, or it could not start at all.
openssl smime -sign -text -in "$KEYS/governance.xml" -out "$OUT/rogue/governance.p7s" \
  -signer "$OUT/rogue/permissions_ca.cert.pem" -inkey "$OUT/rogue/rogue_ca.key.pem"
