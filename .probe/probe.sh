set -x
cd /work/main
T0=$(date +%s.%N)
candump -L vcan0 > .probe/dump.log &
CD=$!
.venv/bin/afc-sim-plant --bus vcan0 --command-timeout 0.3 > .probe/plant.err 2>&1 &
P=$!
.venv/bin/afc-controller --bus vcan0 --config examples/chair.toml > .probe/ctl.err 2>&1 &
C=$!
sleep 25
echo "t=$(echo "$(date +%s.%N) - $T0" | bc)"
cat /proc/net/can/rcvlist_fil
cat /proc/net/can/rcvlist_all
ls /proc/net/can-bcm/ 2>&1
.venv/bin/afc-supervisor --bus vcan0 --periodic kernel --arm-after 1 > .probe/sup.err 2>&1 &
S=$!
sleep 15
ls /proc/net/can-bcm/; for f in /proc/net/can-bcm/*; do echo "== $f"; cat $f; done
cat /proc/net/can/stats
sleep 5
kill -INT $C; sleep 3; kill -INT $S $P; sleep 3; kill -INT $CD
wait
cat .probe/*.err
wc -l .probe/dump.log
grep -c ' vcan0 020#' .probe/dump.log
uptime
