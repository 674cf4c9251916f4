#[test]
fn png_sizes() {
    let (c, w) = mimic_learn::synth::camera_for(mimic_learn::synth::Task::Digit(0));
    let img = mimic_learn::synth::render_table(&c, &w);
    let bytes: Vec<u8> = img.data.iter().flat_map(|d| d.to_be_bytes()).collect();
    for comp in [png::Compression::Fast, png::Compression::Default, png::Compression::Best] {
        for f in [png::FilterType::NoFilter, png::FilterType::Sub, png::FilterType::Up, png::FilterType::Avg, png::FilterType::Paeth] {
            let mut out = Vec::new();
            {
                let mut e = png::Encoder::new(&mut out, img.width, img.height);
                e.set_color(png::ColorType::Grayscale);
                e.set_depth(png::BitDepth::Sixteen);
                e.set_compression(comp);
                e.set_filter(f);
                let mut wr = e.write_header().unwrap();
                wr.write_image_data(&bytes).unwrap();
            }
            let t = std::time::Instant::now();
            eprintln!("{comp:?} {f:?}: {} bytes {:?}", out.len(), t.elapsed());
        }
    }
}
