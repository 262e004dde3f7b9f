"""The Gradio studio layer: components and event wiring only (the engine in ``omni/`` never imports gradio).

Entry point: ``ui.studio.build_studio(pipeline)`` → ``gr.Blocks``; ``ui.studio.launch_options()``.
"""
