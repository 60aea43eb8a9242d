#version 430 core
// Foveated resolution, foveal inset: the mask pass draws the window's polygon (inset.vert)
// over a depth cleared to 0, writing depth 1 inside it, so that the G-buffer pass (depth test
// "<") rejects every fragment outside the window early: the inset's corners cost nothing.
void main() {
    gl_FragDepth = 1.0;
}
