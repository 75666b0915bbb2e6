"""The GNC side: navigation (estimators) and controllers. Never imports the truth side.

It receives only typed records: measurement batches from sensors and the
delta-v the thrusters report having delivered (an IMU's job).
"""
