fn main() {
    println!("grasp-sim");
}
