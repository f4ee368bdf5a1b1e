#!/usr/bin/env bash
# A certificate authority and the certificates of one robot and one viewer for balanced-tunnel
# (docs/remote.md), plus the robot's user/password file. Also a "rogue" certificate from an
# unrelated CA, which the robot must refuse (the tests use it).
#
# Usage: deploy/tunnel/make-certs.sh DIR [ROBOT_HOST...]
#   ROBOT_HOST  the names and addresses the viewer connects to (default robot.local); localhost
#               and 127.0.0.1 are always added. The private keys are mode 0600.
#        deploy/tunnel/make-certs.sh --add-viewer DIR NAME
#   Another viewer, NAME.{pem,key} with the common name NAME (what `balanced-tunnel robot
#   --drive-allow NAME` names), signed by DIR's CA, and its own user NAME in DIR/users.txt.
set -euo pipefail
usage() {
    echo "usage: $0 DIR [ROBOT_HOST...]" >&2
    echo "       $0 --add-viewer DIR NAME" >&2
    exit 2
}
[ $# -ge 1 ] || usage
command -v openssl >/dev/null || { echo "make-certs.sh: openssl is not installed (apt-get install openssl)" >&2; exit 1; }
add_viewer=
if [ "$1" = --add-viewer ]; then
    [ $# -eq 3 ] || usage
    add_viewer=$3
    # A common name the tunnel's --drive-allow and Zenoh's user names both take as it is.
    if ! [[ $add_viewer =~ ^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$ ]]; then
        echo "make-certs.sh: viewer name $add_viewer: use up to 64 letters, digits, '.', '_' and '-'" >&2
        exit 2
    fi
    shift
fi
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

if [ -n "$add_viewer" ]; then
    for f in ca.pem ca.key users.txt; do
        [ -f "$f" ] || { echo "make-certs.sh: $dir/$f is missing: make the CA first ($0 $dir)" >&2; exit 1; }
    done
    [ ! -e "$add_viewer.pem" ] || { echo "make-certs.sh: $dir/$add_viewer.pem exists already" >&2; exit 1; }
    if grep -q "^$add_viewer:" users.txt; then
        echo "make-certs.sh: user $add_viewer is in $dir/users.txt already" >&2
        exit 1
    fi
    leaf "$add_viewer" "DNS:$add_viewer" ca.pem ca.key
    openssl verify -CAfile ca.pem "$add_viewer.pem" >/dev/null
    password=$(openssl rand -hex 16)
    printf '%s:%s\n' "$add_viewer" "$password" >> users.txt
    chmod 600 "$add_viewer.key" users.txt
    chmod 644 "$add_viewer.pem"
    echo "make-certs.sh: $dir: $add_viewer.{pem,key} (common name $add_viewer), user $add_viewer in users.txt (install it on the robot again)"
    echo "make-certs.sh: $add_viewer's password (viewer.json5, auth.usrpwd): user \"$add_viewer\", password $password"
    exit 0
fi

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
