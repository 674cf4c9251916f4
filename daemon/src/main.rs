fn main() {
    eprintln!("mimicd: not built yet");
    std::process::exit(1);
}
