//! PNG rendering: a valid file with the expected size and pixels, decoded with the `png` crate.

use std::fs::File;
use std::io::BufReader;

use motionlake::features::*;

/// A 200-frame, 224-row image with a recognisable pattern: R = frame, G = row, B = 7.
fn pattern() -> MotionImage {
    let (frames, height) = (200usize, 224usize);
    let mut pixels = Vec::with_capacity(frames * height * 3);
    for f in 0..frames {
        for row in 0..height {
            pixels.extend_from_slice(&[f as u8, row as u8, 7]);
        }
    }
    MotionImage { height, frames, pixels }
}

fn decode(path: &std::path::Path) -> (u32, u32, Vec<u8>) {
    let decoder = png::Decoder::new(BufReader::new(File::open(path).unwrap()));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!(info.color_type, png::ColorType::Rgb);
    assert_eq!(info.bit_depth, png::BitDepth::Eight);
    buf.truncate(info.buffer_size());
    (info.width, info.height, buf)
}

#[test]
fn png_has_image_strips_and_legend() {
    let image = pattern();
    let truth = LabelStrip { name: "truth".into(), per_frame: (0..200).map(|f| Some(f / 20)).collect() };
    // Shorter than the image: frames 150.. are unlabelled; frames 10..20 explicitly so.
    let predicted = LabelStrip {
        name: "predicted".into(),
        per_frame: (0..150).map(|f| if (10..20).contains(&f) { None } else { Some(1) }).collect(),
    };
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("take.png");
    let options = RenderOptions { px_per_frame: 2, strip_height: 16 };
    render_png_with(&image, &[truth, predicted], &PRIMITIVE_COLOURS, &options, &path).unwrap();
    let (w, h, data) = decode(&path);
    // Width: 200 frames × 2 px. Height: 224 image rows, a 2 px gap, two 16 px strips each followed
    // by 2 px, and a legend of 4 px padding + 3 lines × 12 px + 4 px (at 400 px the 10 entries wrap
    // after begin_left_step and after reach).
    assert_eq!((w, h), (400, 224 + 2 + 2 * 18 + 4 + 3 * 12 + 4));
    let px = |x: usize, y: usize| -> [u8; 3] {
        let i = (y * w as usize + x) * 3;
        [data[i], data[i + 1], data[i + 2]]
    };
    // The image: frame f at columns 2f and 2f + 1, row 0 on top.
    assert_eq!(px(0, 0), [0, 0, 7]);
    assert_eq!(px(2 * 123 + 1, 45), [123, 45, 7]);
    assert_eq!(px(399, 223), [199, 223, 7]);
    assert_eq!(px(10, 224), [255, 255, 255]); // gap
    // Strip 1 (rows 226..242): frame f has label f / 20. Its name sits at the left end, so look right.
    let strip1 = 226 + 8;
    assert_eq!(px(2 * 150, strip1), PRIMITIVE_COLOURS[7].1);
    assert_eq!(px(2 * 199 + 1, strip1), PRIMITIVE_COLOURS[9].1);
    // Strip 2 (rows 244..260): label 1, unlabelled 10..20 and from 150 on.
    let strip2 = 244 + 8;
    assert_eq!(px(2 * 100, strip2), PRIMITIVE_COLOURS[1].1);
    assert_eq!(px(2 * 15, 244), UNLABELLED);
    assert_eq!(px(2 * 170, strip2), UNLABELLED);
    // Strip names: black text on a white box at the left end.
    let dark = (0..60).flat_map(|x| (244..260).map(move |y| (x, y))).filter(|&(x, y)| px(x, y) == [0, 0, 0]).count();
    assert!(dark > 20, "{dark}");
    // Legend: entry 0 ("none", black) boxed at x 4..13 from y 266; "left_step" at x 50.
    let top = 224 + 2 + 2 * 18 + 4;
    assert_eq!(px(4, top), [64, 64, 64]);
    assert_eq!(px(8, top + 4), PRIMITIVE_COLOURS[0].1);
    assert_eq!(px(54, top + 4), PRIMITIVE_COLOURS[1].1);
    // Second line starts with begin_right_step, third with retrieve.
    assert_eq!(px(8, top + 12 + 4), PRIMITIVE_COLOURS[4].1);
    assert_eq!(px(8, top + 24 + 4), PRIMITIVE_COLOURS[8].1);
    // Some text after the first box.
    let text = (17..40).flat_map(|x| (top..top + 9).map(move |y| (x, y))).filter(|&(x, y)| px(x, y) == [0, 0, 0]).count();
    assert!(text > 10, "{text}");
}

#[test]
fn default_render_is_one_pixel_per_frame_and_fits_the_legend() {
    let dir = tempfile::tempdir().unwrap();
    let image = MotionImage { height: 224, frames: 3, pixels: vec![200; 3 * 224 * 3] };
    let path = dir.path().join("small.png");
    render_png(&image, &[], &PRIMITIVE_COLOURS, &path).unwrap();
    let (w, h, data) = decode(&path);
    // Narrower than the widest legend entry ("begin_right_step": 9 px box + 3 + 16 × 6 px, plus
    // 4 px padding each side), so the canvas takes that width; entries wrap one per line except
    // "turn", which fits after "retrieve": 9 lines.
    assert_eq!((w, h), (116, 224 + 2 + 4 + 9 * 12 + 4));
    assert_eq!(&data[..3], &[200, 200, 200]);
    assert_eq!(&data[3 * 3..3 * 3 + 3], &[255, 255, 255]); // column 3 is past the image
    // No legend, no strips, no frames: still a valid 1-pixel-wide file.
    let empty = MotionImage { height: 224, frames: 0, pixels: vec![] };
    let path = dir.path().join("empty.png");
    render_png(&empty, &[], &[], &path).unwrap();
    assert_eq!(decode(&path).0, 1);
}

#[test]
fn labels_outside_the_palette_are_an_error() {
    let image = MotionImage { height: 4, frames: 2, pixels: vec![0; 2 * 4 * 3] };
    let strip = LabelStrip { name: "bad".into(), per_frame: vec![Some(0), Some(10)] };
    let e = render_rgb(&image, &[strip], &PRIMITIVE_COLOURS, &RenderOptions::default()).unwrap_err();
    assert_eq!(e.kind(), std::io::ErrorKind::InvalidInput);
    assert!(e.to_string().contains("label 10"), "{e}");
}

#[test]
fn palette_is_table_4_1_in_order() {
    let names: Vec<&str> = PRIMITIVE_COLOURS.iter().map(|(n, _)| *n).collect();
    assert_eq!(
        names,
        ["none", "left_step", "right_step", "begin_left_step", "begin_right_step", "end_left_step", "end_right_step", "reach", "retrieve", "turn"]
    );
}

#[test]
fn render_colours_a_custom_primitive_by_its_label_map() {
    // What `motionlake render --label-map mine.toml` draws: a primitive the map defines (`jump`,
    // class `hop`, coloured [1, 2, 3]) gets its map colour in the PNG, not the grey of frames the
    // palette does not know. One canvas type everywhere: viz's, re-exported by features and plot.
    use motionlake::labels::plot;
    use motionlake::labels::vocab::LabelMap;
    use motionlake::labels::Segment;
    let dir = tempfile::tempdir().unwrap();
    let map_path = dir.path().join("mine.toml");
    std::fs::write(&map_path, "name = \"mine\"\ndescription = \"d\"\nclasses = [\"none\", \"hop\"]\n[primitives]\nnone = \"none\"\njump = \"hop\"\n[colours]\nhop = [1, 2, 3]\n").unwrap();
    let map = LabelMap::load(map_path.to_str().unwrap()).unwrap();
    let segments = vec![Segment::new("none", 0, 100), Segment::new("jump", 100, 200)];
    let options = RenderOptions { px_per_frame: 2, strip_height: 16 };
    let canvas: motionlake::viz::Canvas = plot::label_picture(&pattern(), &[("import:gt.csv".into(), segments)], &map, &options).unwrap();
    let _: &Canvas = &canvas;
    let path = dir.path().join("mine.png");
    canvas.write_png(&path).unwrap();
    let (w, _, data) = decode(&path);
    let px = |x: usize, y: usize| -> [u8; 3] {
        let i = (y * w as usize + x) * 3;
        [data[i], data[i + 1], data[i + 2]]
    };
    let strip = 226 + 8;
    assert_eq!(px(2 * 150, strip), [1, 2, 3]);
    assert_eq!(px(2 * 60, strip), motionlake::viz::PRIMITIVE_COLOURS[0].1);
    assert_eq!(PRIMITIVE_COLOURS, motionlake::viz::PRIMITIVE_COLOURS);
}
