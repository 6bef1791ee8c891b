"""The real-time side (``docs/hardware.md``): the loop that calls bcijax's jitted steps once per driver
period (:mod:`.loop`), its safety layer (:mod:`.safety`), the BCI inputs (:mod:`.inputs`), the Jaco2 and
WAM drivers and their simulators (:mod:`.jaco2`, :mod:`.wam`), the two applications (:mod:`.apps`) and
their command line (:mod:`.robot`). Imports bcijax; bcijax never imports this package."""
