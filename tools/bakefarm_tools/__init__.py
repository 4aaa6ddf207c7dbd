"""bakefarm's tools: everything the farm does not ship (the runtime is the ``bakefarm`` package).

    bakefarm examples create DIR          the example asset repository (bakefarm_tools.examples)
    python -m bakefarm_tools.demo         ``make demo``: the farm rebaking a pushed edit
    python -m bakefarm_tools.bench        ``make bench`` (baker, vcs, farm; ``chaos`` on request)
    python -m bakefarm_tools.bench.accuracy   ``make bench-accuracy``: baker vs the Mitsuba reference
    python -m bakefarm_tools.placement_study  ``make bench-placement``: level placement study
    bakefarm_tools.reference              the Mitsuba 3 reference and the stability cases (tests)
    bakefarm_tools.farm_sim               simulated workers (Python protocol clients) for tests

The core package never imports this one; this one imports the core.
"""
