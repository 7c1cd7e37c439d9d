# One piece of a piecewise polynomial trajectory (Crazyswarm's message, same fields): 8 power-basis
# coefficients per axis (c0 + c1 t + ... + c7 t^7, t in s from the piece's start), x/y/z in m, yaw in rad.
float32[] poly_x
float32[] poly_y
float32[] poly_z
float32[] poly_yaw
duration duration
