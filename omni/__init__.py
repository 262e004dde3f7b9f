"""OmniControl Studio engine: text-to-motion diffusion with spatial control of any joint."""
__version__ = "0.1.0"
