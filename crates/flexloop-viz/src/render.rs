//! Offscreen rendering with wgpu: no window, any adapter (Mesa's software Vulkan on a machine
//! without a GPU). Lines are quads with round joins, discs triangle fans, drawn with 4× MSAA into
//! an `Rgba8Unorm` target (raw values, no sRGB conversion) and read back as RGBA bytes.

use super::frame::{Frame, BACKGROUND};
use crate::VizError;
use flexloop_model::mechanism::Point;
use std::path::Path;
use wgpu::util::DeviceExt;

/// An RGBA picture, rows from the top.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// RGBA bytes, row by row.
    pub rgba: Vec<u8>,
}

impl Image {
    /// The pixel at column `x`, row `y` (from the top).
    pub fn pixel(&self, x: u32, y: u32) -> [u8; 4] {
        let i = 4 * (y as usize * self.width as usize + x as usize);
        [
            self.rgba[i],
            self.rgba[i + 1],
            self.rgba[i + 2],
            self.rgba[i + 3],
        ]
    }

    /// Writes the picture as PNG (through a temporary file and a rename).
    pub fn save_png(&self, path: &Path) -> Result<(), VizError> {
        let err = |reason: String| VizError::Png {
            path: path.display().to_string(),
            reason,
        };
        let mut bytes = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut bytes, self.width, self.height);
            enc.set_color(png::ColorType::Rgba);
            enc.set_depth(png::BitDepth::Eight);
            let mut w = enc.write_header().map_err(|e| err(e.to_string()))?;
            w.write_image_data(&self.rgba)
                .map_err(|e| err(e.to_string()))?;
        }
        flexloop_log::write_atomically(path, &bytes).map_err(|e| err(e.to_string()))
    }
}

/// World-to-pixel mapping of a frame into a picture, with a 5 % margin and equal scales.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    /// Pixels per metre.
    pub scale: f64,
    /// World point at the picture's centre.
    pub center: Point,
    /// Picture size, pixels.
    pub width: u32,
    /// Picture size, pixels.
    pub height: u32,
}

impl View {
    /// The view that fits the frame (with a caption: into the part of the picture its title,
    /// scale bar and legend leave free).
    pub fn fit(frame: &Frame, width: u32, height: u32) -> Option<View> {
        let (lo, hi) = frame.bounds()?;
        let size = (hi - lo).sup(&Point::new(1e-3, 1e-3));
        let (w, h) = (width as f64, height as f64);
        let (free_w, free_h) = match frame.caption {
            Some(_) => (
                (w - super::caption::LEGEND_WIDTH).max(0.25 * w),
                (h - 2.0 * super::caption::BAND_HEIGHT).max(0.25 * h),
            ),
            None => (w, h),
        };
        let scale = 0.9 * (free_w / size.x).min(free_h / size.y);
        // The drawing's centre sits at the free part's centre.
        let shift = Point::new(0.5 * (w - free_w), 0.0) / scale;
        Some(View {
            scale,
            center: 0.5 * (lo + hi) + shift,
            width,
            height,
        })
    }

    /// World point to pixel coordinates (x right, y down).
    pub fn to_pixel(&self, p: Point) -> (f64, f64) {
        let d = (p - self.center) * self.scale;
        (
            0.5 * self.width as f64 + d.x,
            0.5 * self.height as f64 - d.y,
        )
    }
}

#[repr(C)]
#[derive(Clone, Copy)]
struct Vertex {
    pos: [f32; 2],
    colour: [u8; 4],
}

fn vertex_bytes(v: &[Vertex]) -> Vec<u8> {
    let mut out = Vec::with_capacity(v.len() * 12);
    for x in v {
        out.extend_from_slice(&x.pos[0].to_le_bytes());
        out.extend_from_slice(&x.pos[1].to_le_bytes());
        out.extend_from_slice(&x.colour);
    }
    out
}

/// The triangles of a frame in clip space.
fn triangles(frame: &Frame, view: &View) -> Vec<Vertex> {
    let (w, h) = (view.width as f64, view.height as f64);
    let clip = |x: f64, y: f64| [(2.0 * x / w - 1.0) as f32, (1.0 - 2.0 * y / h) as f32];
    let mut out = Vec::new();
    let disc = |c: (f64, f64), r: f64, colour: [u8; 4], out: &mut Vec<Vertex>| {
        let n = 24;
        for i in 0..n {
            let a0 = std::f64::consts::TAU * i as f64 / n as f64;
            let a1 = std::f64::consts::TAU * (i + 1) as f64 / n as f64;
            for (x, y) in [
                c,
                (c.0 + r * a0.cos(), c.1 + r * a0.sin()),
                (c.0 + r * a1.cos(), c.1 + r * a1.sin()),
            ] {
                out.push(Vertex {
                    pos: clip(x, y),
                    colour,
                });
            }
        }
    };
    for line in &frame.lines {
        let pts: Vec<(f64, f64)> = line.points.iter().map(|&p| view.to_pixel(p)).collect();
        let half = 0.5 * line.width_px as f64;
        let mut segments: Vec<((f64, f64), (f64, f64))> =
            pts.windows(2).map(|s| (s[0], s[1])).collect();
        if line.closed && pts.len() > 2 {
            segments.push((pts[pts.len() - 1], pts[0]));
        }
        for (a, b) in segments {
            let (dx, dy) = (b.0 - a.0, b.1 - a.1);
            let len = (dx * dx + dy * dy).sqrt();
            if len == 0.0 {
                continue;
            }
            let (nx, ny) = (-dy / len * half, dx / len * half);
            let q = [
                (a.0 + nx, a.1 + ny),
                (a.0 - nx, a.1 - ny),
                (b.0 - nx, b.1 - ny),
                (b.0 + nx, b.1 + ny),
            ];
            for i in [0, 1, 2, 0, 2, 3] {
                out.push(Vertex {
                    pos: clip(q[i].0, q[i].1),
                    colour: line.colour,
                });
            }
        }
        for &p in &pts {
            disc(p, half, line.colour, &mut out);
        }
    }
    for d in &frame.discs {
        disc(
            view.to_pixel(d.center),
            d.radius_px as f64,
            d.colour,
            &mut out,
        );
    }
    if let Some(caption) = &frame.caption {
        for r in super::caption::overlay(caption, frame, view.scale, view.width, view.height) {
            let q = [
                (r.x, r.y),
                (r.x + r.w, r.y),
                (r.x + r.w, r.y + r.h),
                (r.x, r.y + r.h),
            ];
            for i in [0, 1, 2, 0, 2, 3] {
                out.push(Vertex {
                    pos: clip(q[i].0, q[i].1),
                    colour: r.colour,
                });
            }
        }
    }
    out
}

const SHADER: &str = r#"
struct VOut { @builtin(position) pos: vec4<f32>, @location(0) colour: vec4<f32> };
@vertex fn vs_main(@location(0) pos: vec2<f32>, @location(1) colour: vec4<f32>) -> VOut {
    var o: VOut;
    o.pos = vec4<f32>(pos, 0.0, 1.0);
    o.colour = colour;
    return o;
}
@fragment fn fs_main(i: VOut) -> @location(0) vec4<f32> { return i.colour; }
"#;

const SAMPLES: u32 = 4;
const FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8Unorm;

/// A headless wgpu device with the line pipeline.
pub struct Renderer {
    device: wgpu::Device,
    queue: wgpu::Queue,
    pipeline: wgpu::RenderPipeline,
    /// The adapter's name (e.g. `llvmpipe` for Mesa's software Vulkan).
    pub adapter_name: String,
}

impl Renderer {
    /// Opens the first adapter wgpu finds (no surface needed).
    pub fn new() -> Result<Renderer, VizError> {
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle());
        let adapter = pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::default(),
            force_fallback_adapter: false,
            compatible_surface: None,
            ..Default::default()
        }))
        .map_err(|e| VizError::NoAdapter(e.to_string()))?;
        let adapter_name = adapter.get_info().name;
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("flexloop"),
            required_limits: wgpu::Limits::downlevel_defaults(),
            ..Default::default()
        }))
        .map_err(|e| VizError::Device(e.to_string()))?;
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("lines"),
            source: wgpu::ShaderSource::Wgsl(SHADER.into()),
        });
        let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("lines"),
            bind_group_layouts: &[],
            immediate_size: 0,
        });
        let pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("lines"),
            layout: Some(&layout),
            vertex: wgpu::VertexState {
                module: &module,
                entry_point: Some("vs_main"),
                compilation_options: Default::default(),
                buffers: &[Some(wgpu::VertexBufferLayout {
                    array_stride: 12,
                    step_mode: wgpu::VertexStepMode::Vertex,
                    attributes: &wgpu::vertex_attr_array![0 => Float32x2, 1 => Unorm8x4],
                })],
            },
            primitive: wgpu::PrimitiveState::default(),
            depth_stencil: None,
            multisample: wgpu::MultisampleState {
                count: SAMPLES,
                mask: !0,
                alpha_to_coverage_enabled: false,
            },
            fragment: Some(wgpu::FragmentState {
                module: &module,
                entry_point: Some("fs_main"),
                compilation_options: Default::default(),
                targets: &[Some(wgpu::ColorTargetState {
                    format: FORMAT,
                    blend: Some(wgpu::BlendState::REPLACE),
                    write_mask: wgpu::ColorWrites::ALL,
                })],
            }),
            multiview_mask: None,
            cache: None,
        });
        Ok(Renderer {
            device,
            queue,
            pipeline,
            adapter_name,
        })
    }

    /// Draws a frame into a `width × height` picture.
    pub fn render(&self, frame: &Frame, width: u32, height: u32) -> Result<Image, VizError> {
        let view = View::fit(frame, width, height).ok_or(VizError::Empty)?;
        self.render_view(frame, &view)
    }

    /// Draws a frame with a given view.
    pub fn render_view(&self, frame: &Frame, view: &View) -> Result<Image, VizError> {
        let (width, height) = (view.width, view.height);
        let size = wgpu::Extent3d {
            width,
            height,
            depth_or_array_layers: 1,
        };
        let texture = |samples: u32, usage| {
            self.device.create_texture(&wgpu::TextureDescriptor {
                label: None,
                size,
                mip_level_count: 1,
                sample_count: samples,
                dimension: wgpu::TextureDimension::D2,
                format: FORMAT,
                usage,
                view_formats: &[],
            })
        };
        let msaa = texture(SAMPLES, wgpu::TextureUsages::RENDER_ATTACHMENT);
        let resolved = texture(
            1,
            wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
        );
        let verts = triangles(frame, view);
        let buffer = self
            .device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("vertices"),
                contents: &vertex_bytes(&verts),
                usage: wgpu::BufferUsages::VERTEX,
            });
        let row = (4 * width).div_ceil(256) * 256;
        let readback = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size: u64::from(row) * u64::from(height),
            usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
            mapped_at_creation: false,
        });
        let mut enc = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
        {
            let msaa_view = msaa.create_view(&Default::default());
            let resolved_view = resolved.create_view(&Default::default());
            let bg = BACKGROUND.map(|c| f64::from(c) / 255.0);
            let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: None,
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view: &msaa_view,
                    depth_slice: None,
                    resolve_target: Some(&resolved_view),
                    ops: wgpu::Operations {
                        load: wgpu::LoadOp::Clear(wgpu::Color {
                            r: bg[0],
                            g: bg[1],
                            b: bg[2],
                            a: bg[3],
                        }),
                        store: wgpu::StoreOp::Discard,
                    },
                })],
                depth_stencil_attachment: None,
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            pass.set_pipeline(&self.pipeline);
            pass.set_vertex_buffer(0, buffer.slice(..));
            pass.draw(0..verts.len() as u32, 0..1);
        }
        enc.copy_texture_to_buffer(
            wgpu::TexelCopyTextureInfo {
                texture: &resolved,
                mip_level: 0,
                origin: wgpu::Origin3d::ZERO,
                aspect: wgpu::TextureAspect::All,
            },
            wgpu::TexelCopyBufferInfo {
                buffer: &readback,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(row),
                    rows_per_image: Some(height),
                },
            },
            size,
        );
        self.queue.submit([enc.finish()]);
        let slice = readback.slice(..);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        self.device
            .poll(wgpu::PollType::Wait {
                submission_index: None,
                timeout: None,
            })
            .map_err(|e| VizError::Readback(e.to_string()))?;
        rx.recv()
            .map_err(|e| VizError::Readback(e.to_string()))?
            .map_err(|e| VizError::Readback(e.to_string()))?;
        let data = slice
            .get_mapped_range()
            .map_err(|e| VizError::Readback(e.to_string()))?;
        let mut rgba = Vec::with_capacity((4 * width * height) as usize);
        for y in 0..height as usize {
            let start = y * row as usize;
            rgba.extend_from_slice(&data[start..start + 4 * width as usize]);
        }
        drop(data);
        readback.unmap();
        Ok(Image {
            width,
            height,
            rgba,
        })
    }
}
