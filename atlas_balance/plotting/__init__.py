"""Figures: the only place matplotlib is imported (inside functions: importing a plotting
module leaves matplotlib's backend alone).

Conventions, python-control style; every plotting function returns its ``Figure``:

* A function that draws one axes takes ``ax=None`` (keyword): None makes a new figure (pyplot,
  the non-interactive Agg backend, the function's size and layout); given an ``Axes``, it draws
  there and returns ``ax.figure``, leaving that figure's size, layout and backend alone.
  ``fig5_gravity_load``, ``fig_oscillation``, ``fig8_switching``, ``fig_angles``, ``fig_accel``,
  ``fig_torque``, ``fig_sigma`` (:mod:`.figures`) and ``plot_roa`` (:mod:`.roa_plots`).
* A function that lays out several panels takes ``fig=None`` (keyword) instead, where a single
  axes would not do: None makes a new figure; given an empty ``Figure`` (or ``SubFigure``), it
  adds its panels there (their layout is then the caller's: call ``fig.tight_layout()`` or make
  the figure with a layout engine). ``fig_states``, ``fig_angles_difference``, ``run_figure`` (:mod:`.figures`),
  ``plot_atlas_run``, ``plot_identification`` (:mod:`.atlas_plots`), ``plot_calibration``
  (:mod:`.calibration_plots`), ``plot_comparison``
  (:mod:`.compare_plots`), ``plot_robustness`` (:mod:`.robustness_plots`), ``plot_study_ranges``
  (:mod:`.estimation_plots`) and ``plot_tuning``
  (:mod:`.tune_plots`; one panel or three, so it too takes ``fig``).
* A function with a ``path`` argument also saves the figure there (PNG, its own dpi) when
  ``path`` is not None, and still returns the figure, open: a caller that only wanted the file
  closes it with :func:`close_figure`, as the commands do.
* A figure of a run that did not balance says so in its title and in a red box
  (:func:`.figures.run_verdict`); titles name what was run (controller, limits, run length).
* Writers of many figures or of animations are not plotting functions in that sense:
  :func:`.figures.save_figures` saves and closes a dict of figures; ``stick_animation`` and
  ``save_frames_video`` (:mod:`.atlas_plots`) write a GIF/MP4/PNG strip and close what they drew.
"""


def close_figure(fig) -> None:
    """``plt.close(fig)``, for callers that do not import matplotlib (the CLI)."""
    import matplotlib.pyplot as plt

    plt.close(fig)
