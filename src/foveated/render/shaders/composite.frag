#version 430 core
// Foveated resolution, the periphery's upsampling to the target: one bilinear tap per target
// pixel of the 2x2-box image of blur.frag, half a low-resolution texel back (that image's texel
// (i, j) stands at the corner between low-resolution texels i, i+1 and j, j+1). Without BLUR
// (scale 1: nothing to hide) a plain tap of the lit image. The foveal inset is then drawn over
// it, blended by the layout's weight (lighting.frag with FOVEA_BLEND), only inside the window's
// bounding rectangle.
uniform sampler2D u_periphery;   // low-resolution image (alpha 1), bilinear, clamp to edge
uniform vec2 u_size;             // target W, H

out vec4 f_color;

void main() {
    vec2 uv = gl_FragCoord.xy / u_size;
#ifdef BLUR
    uv -= 0.5 / vec2(textureSize(u_periphery, 0));
#endif
    f_color = texture(u_periphery, uv);  // whole vec4: faster on llvmpipe than .rgb
}
