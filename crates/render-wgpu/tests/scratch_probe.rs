#[test]
fn scratch() {
    let h = terrain_core::layout::wgsl_header();
    let r = naga::front::wgsl::parse_str(&h);
    match r { Ok(_) => println!("OK"), Err(e) => println!("{}", e.emit_to_string(&h)) }
}
