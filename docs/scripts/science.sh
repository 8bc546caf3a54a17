#!/bin/bash
# The sweeps behind docs/science.md: 100 seeds per setting, 40 s runs, metrics' curves every
# 5 ticks (0.5 s). Resumable: rerun to finish a killed sweep. OUT defaults to sweeps/.
# On the 2-core test machine, shared, it took about an hour.
set -e
OUT=${OUT:-sweeps}
TFA=${TFA:-tfa}
S="--seeds 100 --stride 5 --chunk 20 --every 30"
SPEED="control.speed_model='constant','proportional'"
# 1. The process twin (each robot on its agent's clock, 2 ms sense-to-command), fig5 and fig6.
for f in fig5 fig6; do
  $TFA sweep $f $S --set "batch.timing='processes'" --set batch.delay=0.002 \
    --grid "$SPEED" --out $OUT/twin-$f
done
# 2. Swarm size n (fig6: SR = 20, d_u = 3, start box 15 x 15, so density grows with n).
$TFA sweep fig6 $S --grid scenario.n=3,5,10,20,50,100 --grid "$SPEED" --out $OUT/n
# 3. d_u / SR (n = 10, SR = 20; d_u = 3 is in sweep 2).
$TFA sweep fig6 $S --grid swarm.d_u=1.5,5,8 --grid "$SPEED" --out $OUT/du
# 4. Density: n = 20 in start boxes of 8, 30 and 45 units a side (15 is in sweep 2).
$TFA sweep fig6 $S --set scenario.n=20 \
  --grid "swarm.box_size=[8.0, 8.0],[30.0, 30.0],[45.0, 45.0]" --out $OUT/density
# 5. Sensor noise: sigma = 1, 5 and 10% of d_u = 3 (n = 10; sigma = 0 is in sweep 2).
$TFA sweep fig6 $S --grid sensor.noise_std=0.03,0.15,0.3 --grid "$SPEED" --out $OUT/noise
# 6. n = 50 and 100 for 120 s (40 s is too short for them).
$TFA sweep fig6 $S --duration 120 --grid scenario.n=50,100 --grid "$SPEED" --out $OUT/n-long
# 7. Stride 1 (metrics as tfa report computes them), fig6, constant speed: sync and twin; and
#    the synchronous runs the twin comparison of README uses.
$TFA sweep fig6 --seeds 100 --chunk 20 --no-plots --out $OUT/s1/sync-fig6
$TFA sweep fig6 --seeds 100 --chunk 20 --no-plots --set "batch.timing='processes'" \
  --set batch.delay=0.002 --out $OUT/s1/twin-fig6
for f in fig5 fig6; do
  $TFA sweep $f $S --grid "$SPEED" --no-plots --out $OUT/sync-$f
done
