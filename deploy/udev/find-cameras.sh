#!/bin/sh
# Prints udev rule lines for the LifeCam Studio cameras currently plugged in, so you can paste
# the right ID_PATH values into /etc/udev/rules.d/99-navcam.rules. Plug the LEFT camera (seen
# from behind the robot) into the port you want to be "left" before running.
set -eu
for dev in /dev/video*; do
    props=$(udevadm info -q property -n "$dev" 2>/dev/null) || continue
    echo "$props" | grep -q '^ID_VENDOR_ID=045e' || continue
    echo "$props" | grep -q '^ID_MODEL_ID=0772' || continue
    index=$(cat "/sys/class/video4linux/$(basename "$dev")/index" 2>/dev/null || echo 0)
    [ "$index" = "0" ] || continue
    path=$(echo "$props" | sed -n 's/^ID_PATH=//p')
    serial=$(echo "$props" | sed -n 's/^ID_SERIAL_SHORT=//p')
    echo "# $dev  serial=${serial:-none}"
    echo "SUBSYSTEM==\"video4linux\", ATTRS{idVendor}==\"045e\", ATTRS{idProduct}==\"0772\", ATTR{index}==\"0\", ENV{ID_PATH}==\"$path\", SYMLINK+=\"navcam-LEFT-OR-RIGHT\""
done
