# A ROS map_server map: 10 m x 6 m at 5 cm per pixel, the lower-left pixel at (-5, -3).
image: small.pgm
resolution: 0.05
origin: [-5.0, -3.0, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
