"""scipy.fft, imported on first use (the tools' start-up loads no scipy)."""


def __getattr__(name):
    import scipy.fft

    return getattr(scipy.fft, name)
