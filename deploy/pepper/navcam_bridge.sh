#!/bin/sh
# Autostart wrapper for the navcam bridge on Pepper (listed under [program] in
# /home/nao/naoqi/preferences/autoload.ini). Waits for NAOqi, runs the bridge with the key and
# the persisted replay floor, appends its JSON event log to bridge.log, restarts it if it exits.
DIR=/home/nao/navcam
cd "$DIR" || exit 1
# NAOqi's services come up a little after the program is launched.
sleep 20
while true; do
    python "$DIR/navcam_bridge.py" --key "$DIR/key" --state "$DIR/floor" \
        >>"$DIR/bridge.log" 2>>"$DIR/bridge.err"
    echo "navcam_bridge exited with status $?; restarting in 5 s" >>"$DIR/bridge.err"
    sleep 5
done
