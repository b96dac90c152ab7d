"""The application layer: the ``rov-hil`` command line and the jobs that assemble the stack for one use.

Each job (``sim``, ``compare``, ``sil``, ``run``, ``firmware-sim``) builds nodes from the core
(:mod:`rov_hil`), the drivers (:mod:`drivers`) and the simulated vehicle (:mod:`firmware_sim`). This
package may import all three; none of them imports it.
"""
