"""The one base class of bad-input errors. Every library error that means "the input you gave
cannot be used" derives from :class:`InputError`; the command line turns it into one line on
stderr and exit status 2."""


class InputError(ValueError):
    """Bad input (parameters, options, files, gains...). The message names the bad value."""
