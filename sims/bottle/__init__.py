"""Chapter 2 bottle world: the real OpenBottle recordings and the pybullet sim.

``openbottle`` loads the real data; ``bottles`` / ``gripper`` / ``world`` are the pybullet world
(bottles with lock mechanisms, a gantry gripper, 10 action controllers, sensors, camera);
``demonstrations`` generates SIMULATED human demonstrations and paired robot executions.
"""
