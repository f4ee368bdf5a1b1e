#!/usr/bin/env bash
# A certificate authority and the certificates of one robot and one viewer for balanced-tunnel
# (docs/remote.md), plus the robot's user/password file. Also a "rogue" certificate from an
# unrelated CA, which the robot must refuse (the tests use it).
#
# Usage: deploy/tunnel/make-certs.sh DIR [ROBOT_HOST...]
#   ROBOT_HOST  the names and addresses the viewer connects to (default robot.local); localhost
#               and 127.0.0.1 are always added. The private keys are mode 0600.
set -euo pipefail
if [ $# -lt 1 ]; then
    echo "usage: $0 DIR [ROBOT_HOST...]" >&2
    exit 2
fi
command -v openssl >/dev/null || { echo "make-certs.sh: openssl is not installed (apt-get install openssl)" >&2; exit 1; }
dir=$1
shift
hosts=("${@:-robot.local}")
mkdir -p "$dir"
cd "$dir"
umask 077

san="DNS:localhost,IP:127.0.0.1"
for h in "${hosts[@]}"; do
    if [[ $h =~ ^[0-9.]+$ || $h == *:* ]]; then san="$san,IP:$h"; else san="$san,DNS:$h"; fi
done

ca() { # NAME KEY CERT
    openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -days 825 \
        -subj "/CN=$1" -keyout "$2" -out "$3" \
        -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" 2>/dev/null
}
leaf() { # NAME SAN CA_CERT CA_KEY
    openssl req -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -subj "/CN=$1" \
        -keyout "$1.key" -out "$1.csr" 2>/dev/null
    printf 'subjectAltName=%s\nbasicConstraints=CA:FALSE\nkeyUsage=critical,digitalSignature\nextendedKeyUsage=serverAuth,clientAuth\n' "$2" > "$1.ext"
    openssl x509 -req -in "$1.csr" -CA "$3" -CAkey "$4" -CAcreateserial -days 825 \
        -extfile "$1.ext" -out "$1.pem" 2>/dev/null
    rm -f "$1.csr" "$1.ext"
}

ca "balanced tunnel CA" ca.key ca.pem
leaf robot "$san" ca.pem ca.key
leaf viewer "DNS:viewer" ca.pem ca.key
ca "not the robot's CA" rogue-ca.key rogue-ca.pem
leaf rogue "DNS:viewer,DNS:localhost,IP:127.0.0.1" rogue-ca.pem rogue-ca.key
openssl verify -CAfile ca.pem robot.pem viewer.pem >/dev/null

password=$(openssl rand -hex 16)
printf 'viewer:%s\n' "$password" > users.txt
chmod 600 ./*.key users.txt
chmod 644 ./*.pem
echo "make-certs.sh: $dir: ca.pem, robot.{pem,key} ($san), viewer.{pem,key}, users.txt"
echo "make-certs.sh: the viewer's password (viewer.json5, auth.usrpwd.password): $password"
