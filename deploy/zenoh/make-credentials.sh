#!/usr/bin/env bash
# Credentials for an authenticating piezod-bridge: Zenoh's user/password
# authentication (only the users written here can connect at all) and its
# access control (default deny; every user may watch, and may query only
# the command key with its own name, piezod/*/*/command/<user>, so the key
# names the sender). The bridge forwards the commands of the operators and
# refuses the viewers' with a reason (deploy/SECURITY.md).
#
#   deploy/zenoh/make-credentials.sh DIR ENDPOINT ROLE:USER…
#   deploy/zenoh/make-credentials.sh /etc/piezod/zenoh tcp/10.0.0.2:7447 operator:alice viewer:bob
#
# Writes into DIR (created 0700):
#   passwords      the bridge's user:password dictionary (0600)
#   operators      the users who steer (the bridge's --operators)
#   bridge.json5   the bridge's Zenoh configuration (--zenoh-config): listen
#                  on ENDPOINT, no multicast, the dictionary, the access rules
#   USER.json5     each user's client configuration (0600): piezoctl
#                  --zenoh-config, piezod.connect(…, zenoh_config=…)
# and prints the bridge's command line. Passwords are 32 random characters:
# Zenoh's handshake sends an HMAC of the password keyed by a nonce, which a
# capture of the link lets anyone test guesses against offline, so they must
# not be guessable. Hand each USER.json5 to its user only.
set -euo pipefail

if [ $# -lt 3 ]; then
    sed -n '2,/^set -euo/p' "$0" | sed '$d; s/^# \{0,1\}//' >&2
    exit 64
fi
dir=$1 endpoint=$2
shift 2
umask 077
mkdir -p "$dir"
dir=$(cd "$dir" && pwd)
: > "$dir/passwords"
: > "$dir/operators"
rules='    { id: "watch-in", permission: "allow", flows: ["ingress"],
      messages: ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"],
      key_exprs: ["piezod/**", "piezod-bridge/**"] },
    { id: "watch-out", permission: "allow", flows: ["egress"],
      messages: ["put", "delete", "liveliness_token", "reply"],
      key_exprs: ["piezod/**", "piezod-bridge/**"] },
    { id: "ask", permission: "allow", flows: ["ingress"], messages: ["query"],
      key_exprs: ["piezod/*/*/sync", "piezod/*/*/run"] },'
subjects='' policies=''
for entry in "$@"; do
    role=${entry%%:*} user=${entry#*:}
    case $role in operator|viewer) ;; *) echo "$entry: the role is operator or viewer" >&2; exit 64 ;; esac
    [[ $user =~ ^[A-Za-z0-9_-]{1,64}$ ]] || { echo "$entry: a user is 1-64 letters, digits, - or _" >&2; exit 64; }
    grep -q "^$user:" "$dir/passwords" && { echo "$user: named twice" >&2; exit 64; }
    password=$(head -c 48 /dev/urandom | base64 | tr -d '/+=\n' | head -c 32)
    echo "$user:$password" >> "$dir/passwords"
    [ "$role" = operator ] && echo "$user" >> "$dir/operators"
    rules+="
    { id: \"as-$user\", permission: \"allow\", flows: [\"ingress\"], messages: [\"query\"], key_exprs: [\"piezod/*/*/command/$user\"] },"
    subjects+="
    { id: \"$user\", usernames: [\"$user\"] },"
    policies+="
    { rules: [\"watch-in\", \"watch-out\", \"ask\", \"as-$user\"], subjects: [\"$user\"] },"
    cat > "$dir/$user.json5" <<CLIENT
{
  "mode": "client",
  "connect": { "endpoints": ["$endpoint"] },
  "scouting": { "multicast": { "enabled": false } },
  "transport": { "auth": { "usrpwd": { "user": "$user", "password": "$password" } } }
}
CLIENT
done
cat > "$dir/bridge.json5" <<BRIDGE
// piezod-bridge's Zenoh configuration, written by deploy/zenoh/make-credentials.sh.
{
  listen: { endpoints: ["$endpoint"] },
  scouting: { multicast: { enabled: false } },
  transport: { auth: { usrpwd: { dictionary_file: "$dir/passwords" } } },
  access_control: {
    enabled: true,
    default_permission: "deny",
    rules: [$rules
    ],
    subjects: [$subjects
    ],
    policies: [$policies
    ],
  },
}
BRIDGE
chmod 644 "$dir/bridge.json5" "$dir/operators"
echo "piezod-bridge --zenoh-config $dir/bridge.json5 --steer authenticated --operators $dir/operators"
