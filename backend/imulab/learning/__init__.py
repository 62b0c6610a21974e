"""Neural calibration: networks that map IMU readings to the rig's joint angles.

The seed's network (5 × 10 tanh) reproduced, a better one (sin/cos targets, standardised
inputs, early stopping), and the hybrid route (the geometric estimate first, the network on
its residual). Models are plain JSON, so predicting needs numpy only; torch trains them.
"""
