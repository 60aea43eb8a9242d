#version 430 core
// Foveated resolution, the periphery's upsampling to the target: one bilinear tap of the
// (already blurred, blur.frag) low-resolution image per target pixel. The foveal inset is then
// drawn over it, blended by the layout's weight (lighting.frag with FOVEA_BLEND), only inside
// the window's bounding rectangle.
uniform sampler2D u_periphery;   // the blurred low-resolution image (alpha 1), bilinear, clamp to edge
uniform vec2 u_size;             // target W, H

out vec4 f_color;

void main() {
    f_color = texture(u_periphery, gl_FragCoord.xy / u_size);  // alpha 1 (lighting.frag); whole vec4: faster on llvmpipe
}
