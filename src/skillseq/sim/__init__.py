"""Layer 7: the simulated e-bike assembly cell in MuJoCo (optional extra ``skillseq[sim]``).

Modules, one concept each:

* :mod:`~skillseq.sim.scene` — the cell's model (Panda from vendored assets, platform, station,
  container, cap, peg) and seeded initial states;
* :mod:`~skillseq.sim.cell` — a running instance with ground-truth readouts;
* :mod:`~skillseq.sim.controller` — torque-level task-space impedance control and reference tracking;
* :mod:`~skillseq.sim.perception` — noisy object poses and the cap-state/defect classifier;
* :mod:`~skillseq.sim.predicates` — success predicates of skills and tasks on the physical state;
* :mod:`~skillseq.sim.demonstrator` — the scripted teacher and demonstration recording;
* :mod:`~skillseq.sim.environment` — the ``Environment`` (``observe``/``track``) for the execution loop;
* :mod:`~skillseq.sim.render` — headless frames, PNG stills, MP4/GIF rollouts.

Nothing outside this package imports mujoco.
"""
