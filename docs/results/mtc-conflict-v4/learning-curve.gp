set datafile separator ','
set terminal pngcairo size 1400,900 font ',10'
set output 'learning-curve.png'
set multiplot layout 2,2 title 'mtc-conflict-v4: periodic held-out evaluation (8 train-split topologies at 3000 veh/h, 500 steps) and learner rate'
set key top left
set grid
set xlabel 'updates'
set arrow 1 from 639875, graph 0 to 639875, graph 1 nohead dt 3 lc rgb '#888888'
set title 'throughput rate'
set ylabel 'x1e-3 per step'
plot 'periodic-eval.csv' every ::1 using 2:4 with linespoints pt 7 ps 0.6 lc rgb '#4477aa' title 'policy', '' every ::1 using 2:7 with lines dt 2 lc rgb '#999999' title 'TL'
set title 'average wait'
set ylabel 's'
plot 'periodic-eval.csv' every ::1 using 2:5 with linespoints pt 7 ps 0.6 lc rgb '#4477aa' title 'policy', '' every ::1 using 2:8 with lines dt 2 lc rgb '#999999' title 'TL'
set title 'collisions'
set ylabel 'per 1000 vehicles'
plot 'periodic-eval.csv' every ::1 using 2:6 with linespoints pt 7 ps 0.6 lc rgb '#4477aa' title 'policy', '' every ::1 using 2:9 with lines dt 2 lc rgb '#999999' title 'TL'
set title 'learner (stage 2 from the dotted line: the fine-tune)'
set xlabel 'wall time (min)'
set ylabel 'updates/s'
unset arrow 1
plot 'learner-rate.csv' every ::1 using 3:4 with lines lc rgb '#228833' notitle
unset multiplot
